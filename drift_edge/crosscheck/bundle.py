"""The reference bundle ``drift-edge reference`` writes on x86 (reference.json + reference.npz)
and its reader: every field and array checked, bounded, against the sha256 it records."""
from __future__ import annotations

import hashlib
import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BadInput
from ..records import SHA256_HEX, is_finite_number, is_int, plain_relative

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


#: the retention fields a results row must hold (the report reads them), and a bundle's x86 retention
_ROW_RETENTION = ("n", *PAIRED, "drop_pts", "drop_ci_pts")
_RECORDED_RETENTION = (*_ROW_RETENTION, "accuracy", "reference_accuracy", "verdict")


def retention_problems(r, w: str, *, recorded: bool = False) -> list[str]:
    """Problems with one retention document named ``w`` (:func:`drift_edge.retention.document_problems`):
    null allowed in a results row; ``recorded`` (a bundle's x86 retention) needs it, both accuracies
    and a verdict too."""
    from ..retention import document_problems
    if r is None and not recorded:
        return []
    return document_problems(r, w, required=_RECORDED_RETENTION if recorded else _ROW_RETENTION)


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
    from ..records import PRECISIONS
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
                problems = retention_problems(a.get("retention"), "retention", recorded=True)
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
    from ..fileio import parse_json, read_text_file, sha256_file
    from ..retention import compare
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
