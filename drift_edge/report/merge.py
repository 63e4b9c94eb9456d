"""Merge bench result files (possibly from several machines) with the export manifests.

The merged document keeps every host block, keyed by host, and tags every result with the key
of the host it was measured on; results never mix across hosts.
"""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from .. import catalog
from ..errors import BadInput
from ..records import ArtifactRecord

SCHEMA_VERSION = 1
PRECISION_ORDER = ("fp32", "bf16", "int8-dynamic", "int8-static")
STATUS_LABEL = {"ok": "ok", "failed-validation": "failed validation", "failed-tolerance": "failed tolerance",
                "inconclusive": "inconclusive", "failed": "failed", "skipped": "skipped"}


def variant_key(runtime: str, precision: str) -> tuple:
    """Runtimes in the catalog's order (:func:`drift_edge.catalog.order_key`), then precisions."""
    p = PRECISION_ORDER.index(precision) if precision in PRECISION_ORDER else len(PRECISION_ORDER)
    return (catalog.order_key(runtime)[0], p, runtime, precision)


def variant_label(runtime: str, precision: str) -> str:
    return f"{catalog.label(runtime)} {precision}"


def _read_json(path: Path, what: str) -> dict:
    from ..fileio import read_json_file
    doc = read_json_file(path, what)    # size, UTF-8, duplicate keys, NaN, nesting: one line each
    if not isinstance(doc, dict):
        raise BadInput(f"{what} {path} must hold a JSON object")
    return doc


def load_results_file(path: str | Path) -> dict:
    """Read one bench results file (the ``drift-edge bench --json`` contract) and check its shape
    and types (:func:`drift_edge.bench.schema.require_valid_results`; fields a report can do without
    may be absent)."""
    from ..bench.schema import require_valid_results
    path = Path(path)
    return require_valid_results(_read_json(path, "bench results"), f"bench results {path}", complete=False)


def host_key(host: dict) -> str:
    """How the report names a machine, everywhere it names one: CPU model, host class and usable
    cores (:func:`drift_edge.console.host_label`), e.g. ``AMD EPYC (avx2, 2 cores)``; never the
    hostname (a cloud VM's says nothing of the machine)."""
    from ..console import host_label
    return host_label(host)


def _same_machine(a: dict, b: dict) -> bool:
    """Two host blocks describe one machine: same hardware and, where both recorded one, the same
    hostname (two boxes of one model stay two hosts)."""
    keys = ("cpu_model", "cores_logical", "cores_physical", "isa")
    if not all(a.get(k) == b.get(k) for k in keys):
        return False
    return not (a.get("hostname") and b.get("hostname") and a["hostname"] != b["hostname"])


def _result_id(r: dict) -> tuple:
    return (r.get("arch"), r.get("preset"), r.get("runtime"), r.get("precision"), int(r.get("threads", 0)),
            int(r.get("batch", 1) or 1))


def merge_results(docs: list[tuple[str, dict]]) -> dict:
    """Merge ``[(source_path, results_doc), ...]``. Hosts are keyed by :func:`host_key`; a second
    machine with the same name (same CPU model, class and cores) gets ``name #2``. A record measured twice on
    one host (same arch, preset, runtime, precision, threads, batch) keeps the later file's copy,
    and the earlier one is counted in ``superseded``."""
    if not docs:
        raise BadInput("no bench results given")
    hosts: dict[str, dict] = {}
    by_id: dict[tuple, dict] = {}
    order: list[tuple] = []
    superseded = 0
    sources = []
    for src, doc in docs:
        host = dict(doc["host"])
        key = host_key(host)
        base, n = key, 1
        while key in hosts and not _same_machine(hosts[key], host):
            n += 1
            key = f"{base} #{n}"
        hosts.setdefault(key, host)
        sources.append({"path": str(src), "host": key, "n_results": len(doc["results"]),
                        "settings": doc.get("settings", {})})
        for r in doc["results"]:
            rec = dict(r)
            rec["host"] = key
            rec["source"] = str(src)
            rid = (key,) + _result_id(rec)
            if rid in by_id:
                superseded += 1
            else:
                order.append(rid)
            by_id[rid] = rec
    return {"schema_version": SCHEMA_VERSION, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "hosts": hosts, "sources": sources, "superseded": superseded,
            "results": [by_id[i] for i in order]}


def load_manifests(exports_dir: str | Path | None) -> dict[str, dict]:
    """Every ``<preset>/<arch>/manifest.json`` under ``exports_dir`` (also accepted: a preset
    folder, an arch folder), keyed ``"<preset>/<arch>"``."""
    if exports_dir is None:
        return {}
    root = Path(exports_dir)
    if not root.exists():
        raise BadInput(f"exports folder {root} not found")
    if not root.is_dir():
        raise BadInput(f"exports {root} is not a folder")
    from ..artifacts import open_export
    out: dict[str, dict] = {}
    paths = sorted(set(root.glob("*/*/manifest.json")) | set(root.glob("*/manifest.json"))
                   | set(root.glob("manifest.json")))
    for p in paths:
        e = open_export(p)          # schema and containment of the manifest itself
        for rec in e.records:       # a report never describes a file outside its export folder
            if rec.has_file:
                e.verify(rec)
        m = dict(e.manifest)
        m["_dir"] = str(e.folder)
        out[f"{m['preset']}/{m['arch']}"] = m
    return out


def records_of(manifest: dict | None) -> list[ArtifactRecord]:
    """The artifact records of a manifest the report read (:func:`load_manifests` validated it)."""
    if not manifest:
        return []
    where = f"{manifest.get('preset')}/{manifest.get('arch')} manifest: artifacts"
    return [ArtifactRecord.from_dict(a, f"{where}[{i}]") for i, a in enumerate(manifest.get("artifacts", []))]


def find_artifact(manifest: dict | None, runtime: str, precision: str,
                  artifact_path: str | None = None) -> ArtifactRecord | None:
    """The manifest's artifact record for one bench result: matched on runtime, precision and the
    artifact's file name, else on runtime and precision, else on the file name alone. (One file can
    back two records: OpenVINO's fp32 and bf16 variants are one IR compiled with two precision hints.)"""
    arts = records_of(manifest)
    name = Path(str(artifact_path)).name if artifact_path else None
    same = [a for a in arts if a.key == (runtime, precision)]
    for a in same:
        if name is None or Path(a.path).name == name:
            return a
    if same:
        return same[0]
    for a in arts:
        if name is not None and Path(a.path).name == name:
            return a
    return None


def stale_measurements(merged: dict, manifests: dict[str, dict]) -> list[str]:
    """``"arch runtime:precision"`` of every measurement whose sha256 is not the one its export's
    manifest now lists: the numbers describe a file the export no longer holds."""
    out = []
    for r in merged["results"]:
        m = manifests.get(f"{r.get('preset')}/{r.get('arch')}")
        if not m or not r.get("sha256"):
            continue
        if r.get("runtime") == "torch":
            now = (m.get("checkpoint") or {}).get("sha256")
        else:
            a = find_artifact(m, r["runtime"], r["precision"], r.get("artifact"))
            now = None if a is None else a.sha256
        label = f"{r['arch']} {r['runtime']}:{r['precision']}"
        if now and now != r["sha256"] and label not in out:
            out.append(label)
    return out


def weights_of(merged: dict, manifests: dict[str, dict]) -> dict[str, set]:
    """``{"random-init": {"tiny/drift", ...}, "trained": {...}}`` from manifests and results."""
    out: dict[str, set] = {}
    for key, m in manifests.items():
        out.setdefault(str(m.get("weights", "unknown")), set()).add(key)
    for r in merged["results"]:
        if r.get("weights"):
            out.setdefault(str(r["weights"]), set()).add(f"{r.get('preset', '?')}/{r['arch']}")
    return out
