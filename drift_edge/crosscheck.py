"""ONNX artifacts exported on x86, checked on another CPU's kernels (docs/arm.md).

``drift-edge reference`` (:mod:`drift_edge.crossref`, on the x86 host that exported) writes a
*reference bundle*: ``reference.json`` and ``reference.npz`` holding the held-out samples, the
fp32 eager PyTorch logits and the x86 deploy-session logits of every ONNX Runtime artifact.
``drift-edge-deploy crosscheck`` (this module, on the board or the emulated Arm lane) loads the same
artifacts through :func:`drift_edge.runtime.load` and measures, on this host's kernels:

- fp32: the largest absolute logit difference from x86 on the parity samples (within
  :data:`FP32_ATOL`) and the top-1 agreement;
- int8 (and any reduced precision): the top-1 agreement with x86's int8 logits on the held-out
  samples (at least :data:`MIN_TOP1_AGREEMENT`), and the accuracy retention against the fp32
  PyTorch reference judged by :func:`drift_edge.retention.compare` at the bundle's tolerance, the
  rule every verdict of drift-edge follows, beside the same figure of the x86 logits.

numpy, onnxruntime (through ``drift_edge.runtime``) and the standard library only: this module is
part of the slim ``drift-edge-runtime`` distribution, which has no torch, onnx or tqdm.
"""
from __future__ import annotations

import hashlib
import os
import re
import time
import zipfile
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import BadInput
from .records import SHA256_HEX, is_finite_number, is_int, plain_relative

__all__ = ["BATCH", "FP32_ATOL", "KIND", "MIN_TOP1_AGREEMENT", "REFERENCE_JSON", "REFERENCE_KIND", "REFERENCE_NPZ",
           "SCHEMA_VERSION", "Bundle", "ReferenceArtifact", "ReferenceExport", "console_table", "crosscheck",
           "read_bundle", "validate_results"]

SCHEMA_VERSION = 1
REFERENCE_KIND = "drift-edge reference"
KIND = "drift-edge crosscheck"
REFERENCE_JSON = "reference.json"
REFERENCE_NPZ = "reference.npz"
#: largest |fp32 logit difference| from x86 accepted on the parity samples
FP32_ATOL = 1e-4
#: smallest top-1 agreement of an int8 artifact with x86's int8 logits accepted
MIN_TOP1_AGREEMENT = 0.99
#: samples per call of the deploy session, as ``drift_edge.heldout`` runs them on x86
BATCH = 64
#: what a reference bundle may weigh: reference.json, and reference.npz (the edge preset's 2016
#: held-out samples are 793 MB)
MAX_REFERENCE_JSON_BYTES = 16 << 20
MAX_NPZ_BYTES = 4 << 30
MAX_EXPORTS = 64
MAX_ARTIFACTS = 32
MAX_SAMPLES = 1 << 20
MAX_CLASSES = 4096
#: tolerances a bundle may state, in points
MAX_TOLERANCE_PTS = 100.0
#: the paired counts a recorded retention must agree with its logits on
PAIRED = ("both_right", "b", "c", "both_wrong")
#: array names in reference.npz, and preset/arch names
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,127}$")
#: header bytes a .npy member may add to its data
_NPY_SLACK = 1 << 16
_F32, _I64 = np.dtype("<f4"), np.dtype("<i8")


# ---------------------------------------------------------------- the bundle
@dataclass(frozen=True)
class ReferenceArtifact:
    """One ONNX Runtime artifact of the bundle and its x86 logits (``n`` rows)."""
    path: str
    runtime: str
    precision: str
    sha256: str
    status: str
    logits: np.ndarray
    retention: dict | None           # the x86 retention recorded (reduced precisions only)

    @property
    def is_fp32(self) -> bool:
        return self.precision == "fp32"

    @property
    def label(self) -> str:
        return f"{self.runtime}:{self.precision}"


@dataclass(frozen=True)
class ReferenceExport:
    """One export of the bundle: its held-out samples, the fp32 PyTorch logits, its artifacts."""
    preset: str
    arch: str
    manifest: str                    # relative to the export root
    class_names: tuple[str, ...]
    input_shape: tuple[int, int, int]
    n: int
    parity_n: int
    x: np.ndarray
    y: np.ndarray
    reference_logits: np.ndarray
    artifacts: tuple[ReferenceArtifact, ...]

    @property
    def key(self) -> str:
        return f"{self.preset}/{self.arch}"


@dataclass(frozen=True)
class Bundle:
    folder: Path
    host: dict
    tolerance_pts: float
    npz_sha256: str
    json_sha256: str
    created: str | None
    exports: tuple[ReferenceExport, ...]


def _bad(where: str, what: str) -> BadInput:
    return BadInput(f"reference bundle {where}: {what}; make it again with `drift-edge reference` on x86 and copy "
                    "the whole folder")


def _expected_arrays(doc: dict, where: str) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Every array reference.json names, with the shape and dtype it must have; the export
    entries checked on the way."""
    from .records import PRECISIONS
    want: dict[str, tuple[tuple[int, ...], np.dtype]] = {}

    def need(name, shape, dtype, w):
        if not isinstance(name, str) or not _NAME.match(name):
            raise _bad(w, f"array name {str(name)[:64]!r} must be a plain name ({_NAME.pattern})")
        if name in want and want[name] != (shape, dtype):
            raise _bad(w, f"array {name} is named for two shapes, {list(want[name][0])} and {list(shape)}")
        want[name] = (shape, dtype)

    exports = doc.get("exports")
    if not isinstance(exports, list) or not 1 <= len(exports) <= MAX_EXPORTS:
        raise _bad(where, f"exports must be a list of 1..{MAX_EXPORTS} entries")
    seen = set()
    for i, e in enumerate(exports):
        w = f"{where}: exports[{i}]"
        if not isinstance(e, dict):
            raise _bad(w, "not an object")
        for k in ("preset", "arch"):
            if not isinstance(e.get(k), str) or not _NAME.match(e[k]):
                raise _bad(w, f"{k} must be a plain name")
        if (e["preset"], e["arch"]) in seen:
            raise _bad(w, f"{e['preset']}/{e['arch']} is listed twice")
        seen.add((e["preset"], e["arch"]))
        if not plain_relative(e.get("manifest")) or not e["manifest"].endswith("manifest.json"):
            raise _bad(w, "manifest must be a plain relative path to a manifest.json under the export root")
        names = e.get("class_names")
        if not (isinstance(names, list) and 1 <= len(names) <= MAX_CLASSES and all(isinstance(c, str) for c in names)):
            raise _bad(w, "class_names must be a non-empty list of strings")
        shape = e.get("input_shape")
        if not (isinstance(shape, list) and len(shape) == 3 and all(is_int(s) and 0 < s <= 1 << 16 for s in shape)):
            raise _bad(w, "input_shape must be [bands, H, W] of positive integers")
        n, pn = e.get("n"), e.get("parity_n")
        if not is_int(n) or not 1 <= n <= MAX_SAMPLES:
            raise _bad(w, f"n must be an integer in 1..{MAX_SAMPLES}")
        if not is_int(pn) or not 1 <= pn <= n:
            raise _bad(w, "parity_n must be an integer in 1..n")
        c = len(names)
        need(e.get("x"), (n, *shape), _F32, w)
        need(e.get("y"), (n,), _I64, w)
        need(e.get("reference_logits"), (n, c), _F32, w)
        arts = e.get("artifacts")
        if not isinstance(arts, list) or not 1 <= len(arts) <= MAX_ARTIFACTS:
            raise _bad(w, f"artifacts must be a list of 1..{MAX_ARTIFACTS} entries")
        keys = set()
        for j, a in enumerate(arts):
            wa = f"{w}.artifacts[{j}]"
            if not isinstance(a, dict):
                raise _bad(wa, "not an object")
            if a.get("runtime") != "onnxruntime":
                raise _bad(wa, "runtime must be onnxruntime (the bundle checks ONNX artifacts)")
            if a.get("precision") not in PRECISIONS:
                raise _bad(wa, f"precision must be one of {', '.join(PRECISIONS)}")
            if (a["runtime"], a["precision"]) in keys:
                raise _bad(wa, f"{a['runtime']}:{a['precision']} is listed twice")
            keys.add((a["runtime"], a["precision"]))
            if not plain_relative(a.get("path")):
                raise _bad(wa, "path must be a plain relative path inside the export folder")
            if not isinstance(a.get("sha256"), str) or not SHA256_HEX.match(a["sha256"]):
                raise _bad(wa, "sha256 must be 64 lower-case hex digits")
            if not isinstance(a.get("status"), str):
                raise _bad(wa, "status must be a string")
            rows = pn if a["precision"] == "fp32" else n
            if a.get("n") != rows:
                raise _bad(wa, f"n must be {rows} ({'parity_n' if rows == pn else 'n'} of its export)")
            if a["precision"] != "fp32":
                problems = _retention_problems(a.get("retention"), "retention", recorded=True)
                if problems:
                    raise _bad(wa, problems[0])
            need(a.get("logits"), (rows, c), _F32, wa)
    return want


def _read_arrays(npz: Path, want: dict, where: str) -> dict[str, np.ndarray]:
    """The arrays of reference.npz, exactly those ``want`` names, each of its shape and dtype,
    read with ``allow_pickle=False``; every member's declared size bounded before it is read."""
    members = {f"{k}.npy": k for k in want}
    try:
        with zipfile.ZipFile(npz) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise _bad(where, f"{REFERENCE_NPZ} is not an npz archive ({type(e).__name__})") from None
    names = [i.filename for i in infos]
    if len(set(names)) != len(names):
        raise _bad(where, f"{REFERENCE_NPZ} holds a member twice")
    extra, missing = sorted(set(names) - set(members)), sorted(set(members) - set(names))
    if extra or missing:
        what = f"holds {extra[0][:64]!r}, which reference.json does not name" if extra else \
            f"lacks the array {members[missing[0]]} that reference.json names"
        raise _bad(where, f"{REFERENCE_NPZ} {what}")
    for i in infos:
        shape, dtype = want[members[i.filename]]
        if i.file_size > int(np.prod(shape, dtype=np.int64)) * dtype.itemsize + _NPY_SLACK:
            raise _bad(where, f"{REFERENCE_NPZ}: {i.filename} declares {i.file_size} bytes, more than a "
                              f"{list(shape)} {dtype.name} array")
    out = {}
    try:
        with np.load(npz, allow_pickle=False) as f:
            for name, (shape, dtype) in want.items():
                a = f[name]
                if a.dtype != dtype or a.shape != shape:
                    raise _bad(where, f"array {name} is {a.dtype.str} {list(a.shape)}, expected {dtype.str} "
                                      f"{list(shape)}")
                if a.dtype.kind == "f" and not np.isfinite(a).all():
                    raise _bad(where, f"array {name} holds NaN or Inf values")
                out[name] = a
    except BadInput:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as e:   # object arrays, corrupt members
        raise _bad(where, f"{REFERENCE_NPZ} cannot be read without pickle ({type(e).__name__}: "
                          f"{str(e).splitlines()[0][:120] if str(e) else ''})") from None
    return out


def read_bundle(folder: str | os.PathLike) -> Bundle:
    """The reference bundle in ``folder``, validated: reference.json's schema, reference.npz's
    size and sha256 against it, every array's shape, dtype and values (finite, labels in range),
    and every recorded x86 retention against the x86 logits it was computed from. BadInput in
    one line on anything malformed."""
    from .fileio import parse_json, read_text_file, sha256_file
    from .retention import compare
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(f"reference bundle {folder} is not a folder; give the folder `drift-edge reference --out` wrote")
    jp, npz = folder / REFERENCE_JSON, folder / REFERENCE_NPZ
    text = read_text_file(jp, "reference bundle file", max_bytes=MAX_REFERENCE_JSON_BYTES)
    doc = parse_json(text, f"reference bundle file {jp}")
    where = str(jp)
    if not isinstance(doc, dict) or doc.get("kind") != REFERENCE_KIND:
        raise _bad(where, f"not a drift-edge reference bundle (kind must be {REFERENCE_KIND!r})")
    if doc.get("schema_version") != SCHEMA_VERSION or not is_int(doc.get("schema_version")):
        raise _bad(where, f"schema_version must be {SCHEMA_VERSION}, this version's")
    tol = doc.get("tolerance_pts")
    if not is_finite_number(tol) or abs(tol) > MAX_TOLERANCE_PTS:
        raise _bad(where, f"tolerance_pts must be a finite number of points within +-{MAX_TOLERANCE_PTS:g}")
    if not isinstance(doc.get("host"), dict):
        raise _bad(where, "host must be an object (the x86 host record)")
    rec = doc.get("npz")
    if not (isinstance(rec, dict) and rec.get("file") == REFERENCE_NPZ and isinstance(rec.get("sha256"), str)
            and SHA256_HEX.match(rec["sha256"]) and is_int(rec.get("bytes")) and 0 < rec["bytes"] <= MAX_NPZ_BYTES):
        raise _bad(where, f"npz must record file {REFERENCE_NPZ!r}, its sha256 and its size (at most "
                          f"{MAX_NPZ_BYTES >> 30} GB)")
    want = _expected_arrays(doc, where)
    if npz.is_symlink() or not npz.is_file():
        raise BadInput(f"reference bundle {folder}: {REFERENCE_NPZ} is missing (or not a regular file); copy the whole "
                       "folder `drift-edge reference` wrote")
    size = npz.stat().st_size
    if size != rec["bytes"]:
        raise BadInput(f"reference bundle {folder}: {REFERENCE_NPZ} is {size} bytes, reference.json records "
                       f"{rec['bytes']}: it was truncated or changed in transit; copy the folder again")
    got = sha256_file(npz)
    if got != rec["sha256"]:
        raise BadInput(f"reference bundle {folder}: {REFERENCE_NPZ} sha256 {got[:12]}... does not match "
                       f"reference.json's {rec['sha256'][:12]}...: it was changed in transit; copy the folder again")
    arrays = _read_arrays(npz, want, str(npz))
    exports = []
    for i, e in enumerate(doc["exports"]):
        w = f"{where}: exports[{i}]"
        c = len(e["class_names"])
        y = arrays[e["y"]]
        if y.size and (int(y.min()) < 0 or int(y.max()) >= c):
            raise _bad(w, f"labels {e['y']} lie outside 0..{c - 1}")
        ref = arrays[e["reference_logits"]]
        arts = []
        for j, a in enumerate(e["artifacts"]):
            logits = arrays[a["logits"]]
            if a["precision"] != "fp32":
                r = compare(ref, logits, y, c, tolerance_pts=tol)
                mine = a["retention"]
                if (r.both_right, r.b, r.c, r.both_wrong, r.verdict) != (*(mine[k] for k in PAIRED), mine["verdict"]):
                    raise _bad(f"{w}.artifacts[{j}]", f"the recorded x86 retention (b={mine['b']}, c={mine['c']}, "
                                                      f"{mine['verdict']}) is not what its logits give (b={r.b}, "
                                                      f"c={r.c}, {r.verdict}) at {tol:g} pts")
            arts.append(ReferenceArtifact(a["path"], a["runtime"], a["precision"], a["sha256"], a["status"], logits,
                                          a.get("retention")))
        exports.append(ReferenceExport(e["preset"], e["arch"], e["manifest"], tuple(e["class_names"]),
                                       tuple(e["input_shape"]), e["n"], e["parity_n"], arrays[e["x"]], y, ref,
                                       tuple(arts)))
    created = doc.get("created") if isinstance(doc.get("created"), str) else None
    return Bundle(folder, doc["host"], float(tol), rec["sha256"], hashlib.sha256(text.encode("utf-8")).hexdigest(),
                  created, tuple(exports))


# ---------------------------------------------------------------- the check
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
    from .artifacts import open_export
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
    from . import __version__
    from .backends import check_threads, run_batched
    from .catalog import emulation_note
    from .hostinfo import emulation, host_info
    from .retention import compare
    from .runtime import load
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
    from .mdtable import console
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


# ---------------------------------------------------------------- reading results back
MAX_ROWS = MAX_EXPORTS * MAX_ARTIFACTS


#: the retention fields a results row must hold (the report reads them), and a bundle's x86 retention
_ROW_RETENTION = ("n", *PAIRED, "drop_pts", "drop_ci_pts")
_RECORDED_RETENTION = (*_ROW_RETENTION, "accuracy", "reference_accuracy", "verdict")


def _retention_problems(r, w: str, *, recorded: bool = False) -> list[str]:
    """Problems with one retention document named ``w`` (:func:`drift_edge.retention.document_problems`):
    null allowed in a results row; ``recorded`` (a bundle's x86 retention) needs it, both accuracies
    and a verdict too."""
    from .retention import document_problems
    if r is None and not recorded:
        return []
    return document_problems(r, w, required=_RECORDED_RETENTION if recorded else _ROW_RETENTION)


def validate_results(doc) -> list[str]:
    """Problems with a crosscheck results document (empty when it follows the schema): every field
    a reader (``drift-edge report``) uses, of its type, so a hostile file is refused, not run."""
    if not isinstance(doc, dict):
        return ["not a JSON object"]
    if doc.get("kind") != KIND:
        return [f"not a drift-edge crosscheck results file (kind must be {KIND!r})"]
    errs = []
    if not is_int(doc.get("schema_version")) or doc.get("schema_version") != SCHEMA_VERSION:
        errs.append(f"schema_version must be {SCHEMA_VERSION}")
    host = doc.get("host")
    if not isinstance(host, dict):
        errs.append("host must be an object")
    else:
        for k in ("cpu_model", "host_class", "machine"):
            if not isinstance(host.get(k), str):
                errs.append(f"host.{k} must be a string")
        if not isinstance(host.get("emulated"), bool):
            errs.append("host.emulated must be true or false")
        if host.get("emulator") is not None and not isinstance(host.get("emulator"), str):
            errs.append("host.emulator must be a string or null")
    ref = doc.get("reference")
    if not isinstance(ref, dict) or not isinstance(ref.get("host"), dict) or not is_finite_number(ref.get("tolerance_pts")) \
            or not isinstance(ref.get("sha256"), str):
        errs.append("reference must be an object with host, sha256 and tolerance_pts")
    elif any(not isinstance(v, str) for v in ref["host"].values()):
        errs.append("reference.host must hold strings only")
    if not isinstance(doc.get("passed"), bool):
        errs.append("passed must be true or false")
    fails = doc.get("failures")
    if not isinstance(fails, list) or not all(isinstance(f, str) for f in fails):
        errs.append("failures must be a list of strings")
    elif doc.get("passed") is True and fails:
        errs.append("passed is true but failures are listed")
    rows = doc.get("rows")
    if not isinstance(rows, list) or len(rows) > MAX_ROWS:
        return errs + [f"rows must be a list of at most {MAX_ROWS} rows"]
    for i, r in enumerate(rows):
        w = f"rows[{i}]"
        if not isinstance(r, dict):
            errs.append(f"{w} must be an object")
            continue
        for k in ("preset", "arch", "path", "runtime", "precision", "sha256"):
            if not isinstance(r.get(k), str):
                errs.append(f"{w}.{k} must be a string")
        if not is_int(r.get("n")) or r["n"] < 1:
            errs.append(f"{w}.n must be a positive integer")
        p, g = r.get("parity"), r.get("agreement")
        if (p is None) == (g is None):
            errs.append(f"{w} must hold parity (fp32) or agreement (int8), one of them")
        if p is not None and not (isinstance(p, dict) and is_finite_number(p.get("max_abs_diff")) and is_finite_number(p.get("atol"))
                                  and is_finite_number(p.get("top1_agreement")) and isinstance(p.get("passed"), bool)
                                  and is_int(p.get("n"))):
            errs.append(f"{w}.parity must hold n, max_abs_diff, top1_agreement, atol and passed")
        if g is not None:
            if not (isinstance(g, dict) and is_finite_number(g.get("top1_agreement")) and is_int(g.get("n_differ"))
                    and is_int(g.get("n")) and is_finite_number(g.get("max_abs_diff")) and isinstance(g.get("passed"), bool)):
                errs.append(f"{w}.agreement must hold n, top1_agreement, n_differ, max_abs_diff and passed")
            elif r.get("retention_target") is None:
                errs.append(f"{w}.retention_target must be given for an int8 row")
        errs += _retention_problems(r.get("retention_target"), f"{w}.retention_target")
        errs += _retention_problems(r.get("retention_reference_host"), f"{w}.retention_reference_host")
        if r.get("timing_note") is not None and not isinstance(r.get("timing_note"), str):
            errs.append(f"{w}.timing_note must be a string")
    return errs
