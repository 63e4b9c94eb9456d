"""The check on this host's kernels: fp32 parity with x86, int8 top-1 agreement with x86 and int8
retention judged by drift_edge.retention; the console table of its rows."""
from __future__ import annotations

import os
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import BadInput
from ..records import is_finite_number, is_int
from .bundle import BATCH, FP32_ATOL, KIND, MIN_TOP1_AGREEMENT, SCHEMA_VERSION, Bundle


def _host_summary(host: dict) -> dict:
    """What the results say of the x86 host that made the bundle (strings it recorded, nothing else)."""
    out = {k: host.get(k) for k in ("cpu_model", "machine", "host_class", "hostname", "os")
           if isinstance(host.get(k), str)}
    versions = host.get("versions")
    if isinstance(versions, dict) and isinstance(versions.get("onnxruntime"), str):
        out["onnxruntime"] = versions["onnxruntime"]
    return out


def _matching_exports(exports_dir, bundle: Bundle) -> list:
    """Every export the bundle names, opened and matched to it (preset, arch, classes, input,
    each artifact's record and sha256) before anything runs."""
    from ..artifacts import open_export
    root = Path(exports_dir)
    out = []
    for e in bundle.exports:
        export = open_export(root / e.manifest)
        if (export.preset, export.arch) != (e.preset, e.arch):
            raise BadInput(f"{export.manifest_path} describes {export.preset}/{export.arch}, the bundle {e.key}; "
                           "give the --exports root the reference was made from")
        if tuple(export.manifest["class_names"]) != e.class_names or tuple(export.input_shape) != e.input_shape:
            raise BadInput(f"{export.manifest_path}: classes or input shape differ from the bundle's for {e.key}; "
                           "it was exported again since the reference was made: run `drift-edge reference` again")
        for a in e.artifacts:
            rec = next((r for r in export.records if (r.runtime, r.precision) == (a.runtime, a.precision)), None)
            if rec is None or not rec.has_file:
                raise BadInput(f"{export.manifest_path} holds no {a.label} artifact, the bundle does: it was exported "
                               "again since the reference was made; run `drift-edge reference` again and copy both")
            if rec.sha256 != a.sha256 or os.path.normpath(rec.path) != os.path.normpath(a.path):
                raise BadInput(f"{e.key} {a.label}: {rec.path} (sha256 {str(rec.sha256)[:12]}...) was exported again "
                               f"since the reference was made (the bundle has {a.sha256[:12]}...); run `drift-edge "
                               "reference` again on x86 and copy the export and the bundle together")
        out.append(export)
    return out


def _fmt_drop(r: dict | None) -> str:
    if not r:
        return "-"
    lo, hi = r["drop_ci_pts"]
    return f"{r['drop_pts']:+.2f} pts [{lo:+.2f}, {hi:+.2f}] {r['verdict']}"


def crosscheck(exports_dir, bundle: Bundle, *, threads: int | None = None, samples: int | None = None,
               fp32_atol: float = FP32_ATOL, log=None) -> dict:
    """Every artifact the bundle names, loaded from ``exports_dir`` through
    :func:`drift_edge.runtime.load` (containment and sha256 as always; it must be the very file
    the bundle was made from) and run on this host: the results document (module docstring;
    docs/arm.md, "The results"). ``samples``: the first this many held-out samples only (a slow
    host); ``log``: called with one line per artifact."""
    from .. import __version__
    from ..backends import check_threads
    from ..batching import run_batched
    from ..catalog import emulation_note
    from ..hostinfo import emulation, host_info
    from ..retention import compare
    from ..runtime import load
    threads = check_threads(threads)
    if samples is not None and (not is_int(samples) or samples < 1):
        raise BadInput(f"samples must be a positive integer, got {samples!r}")
    if not is_finite_number(fp32_atol) or fp32_atol <= 0:
        raise BadInput(f"the fp32 tolerance must be a positive number, got {fp32_atol!r}")
    for e in bundle.exports:
        if samples is not None and samples > e.n:
            raise BadInput(f"--samples {samples}: the bundle holds {e.n} held-out samples of {e.key}")
    exports = _matching_exports(exports_dir, bundle)       # every file matched before anything runs
    host, emu = host_info(), emulation()
    note = emulation_note(host)
    timing_note = note or "wall time of the check, not a latency (drift-edge bench measures latency)"
    tol = bundle.tolerance_pts
    rows, failures = [], []
    t_all = time.perf_counter()
    for e, export in zip(bundle.exports, exports):
        n = e.n if samples is None else samples
        pn = min(e.parity_n, n)
        c = len(e.class_names)
        for a in e.artifacts:
            clf = load(export.manifest_path, runtime=a.runtime, precision=a.precision, threads=threads,
                       allow_failed=True)
            if clf.artifact.sha256 != a.sha256:
                raise BadInput(f"{clf.path}: exported again since the reference was made; run `drift-edge reference` "
                               "again")
            row = {"preset": e.preset, "arch": e.arch, "path": a.path, "runtime": a.runtime, "precision": a.precision,
                   "status": a.status, "sha256": a.sha256, "parity": None, "agreement": None,
                   "retention_target": None, "retention_reference_host": None}
            t0 = time.perf_counter()
            if a.is_fp32:
                got = run_batched(clf.logits, e.x[:pn], BATCH)
                ref = a.logits[:pn]
                diff = float(np.abs(got - ref).max())
                row["n"] = pn
                row["parity"] = {"n": pn, "max_abs_diff": diff,
                                 "top1_agreement": float((got.argmax(1) == ref.argmax(1)).mean()),
                                 "atol": float(fp32_atol), "passed": diff <= fp32_atol}
                if diff > fp32_atol:
                    failures.append(f"{e.key} {a.label}: fp32 logits differ from x86's by up to {diff:.3g} on {pn} "
                                    f"samples (tolerance {fp32_atol:g})")
                said = f"fp32 max |logit diff| vs x86 {diff:.2e} on {pn} samples"
            else:
                got = run_batched(clf.logits, e.x[:n], BATCH)
                x86 = a.logits[:n]
                differ = int((got.argmax(1) != x86.argmax(1)).sum())
                agree = 1.0 - differ / n
                row["n"] = n
                row["agreement"] = {"n": n, "top1_agreement": agree, "n_differ": differ,
                                    "max_abs_diff": float(np.abs(got - x86).max()),
                                    "min_top1_agreement": MIN_TOP1_AGREEMENT, "passed": agree >= MIN_TOP1_AGREEMENT}
                here = compare(e.reference_logits[:n], got, e.y[:n], c, tolerance_pts=tol).to_dict()
                there = compare(e.reference_logits[:n], x86, e.y[:n], c, tolerance_pts=tol).to_dict()
                row["retention_target"], row["retention_reference_host"] = here, there
                if agree < MIN_TOP1_AGREEMENT:
                    failures.append(f"{e.key} {a.label}: top-1 agrees with x86's int8 on {100 * agree:.2f} % of {n} "
                                    f"samples ({differ} differ; at least {100 * MIN_TOP1_AGREEMENT:g} % required)")
                if here["verdict"] == "failed-tolerance":
                    failures.append(f"{e.key} {a.label}: accuracy retention on this host's kernels failed the "
                                    f"{tol:g} pts tolerance: drop {_fmt_drop(here)} on {n} samples (x86: "
                                    f"{_fmt_drop(there)})")
                said = (f"top-1 vs x86 {agree:.4f} ({differ} of {n} differ); drop here {_fmt_drop(here)}, "
                        f"x86 {_fmt_drop(there)}")
            row["eval_seconds"] = round(time.perf_counter() - t0, 3)
            row["timing_note"] = timing_note
            rows.append(row)
            if log:
                log(f"crosscheck {e.key} {a.label}: {said} ({row['eval_seconds']:.1f} s"
                    + (", emulated" if note else "") + ")")
    return {
        "schema_version": SCHEMA_VERSION, "kind": KIND, "created": datetime.now(timezone.utc).isoformat(),
        "tool_version": __version__, "host": host, "emulation": emu,
        "reference": {"folder": str(bundle.folder), "sha256": bundle.npz_sha256,
                      "reference_json_sha256": bundle.json_sha256, "created": bundle.created,
                      "host": _host_summary(bundle.host), "tolerance_pts": tol},
        "settings": {"threads": threads, "samples": samples, "fp32_atol": float(fp32_atol),
                     "min_top1_agreement": MIN_TOP1_AGREEMENT, "tolerance_pts": tol, "batch": BATCH},
        "rows": rows, "seconds": round(time.perf_counter() - t_all, 3), "timing_note": timing_note,
        "passed": not failures, "failures": failures,
    }


def row_passed(r: dict) -> bool:
    """Whether one results row held: fp32 parity within its tolerance; int8 top-1 agreement with
    x86 at least the minimum and its retention on the target not ``failed-tolerance``."""
    if r.get("parity") is not None:
        return bool(r["parity"]["passed"])
    return bool(r["agreement"]["passed"]) and (r.get("retention_target") or {}).get("verdict") != "failed-tolerance"


def console_table(doc: dict) -> str:
    """The results as a console table (drift_edge.mdtable), one row per artifact."""
    from ..mdtable import console
    body = []
    for r in doc["rows"]:
        if r.get("parity") is not None:
            p = r["parity"]
            vs = f"max |diff| {p['max_abs_diff']:.2e} ({p['n']})"
        else:
            g = r["agreement"]
            vs = f"top-1 {g['top1_agreement']:.4f} ({g['n_differ']}/{g['n']} differ)"
        body.append([f"{r['preset']}/{r['arch']}", r["path"], r["precision"], vs, _fmt_drop(r["retention_target"]),
                     _fmt_drop(r["retention_reference_host"]), "ok" if row_passed(r) else "FAILED"])
    return console(["export", "artifact", "precision", "vs x86", "retention here", "retention on x86", "check"], body,
                   align="lllllll")
