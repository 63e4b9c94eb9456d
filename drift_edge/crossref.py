"""The x86 side of the Arm cross-check (docs/arm.md): ``drift-edge reference`` writes a reference
bundle that ``drift-edge-deploy crosscheck`` (:mod:`drift_edge.crosscheck`) checks another CPU's
kernels against.

For every export with trained weights and every ONNX Runtime artifact in its manifest, the bundle
holds what the target needs and cannot make itself (it has no torch and no training data):

- the held-out samples the export was evaluated on (:func:`drift_edge.heldout.heldout_samples`),
  ``x`` float32 and ``y`` int64, a prefix of ``samples`` of them when given;
- the fp32 reference: eager PyTorch rebuilt from the export's verified checkpoint, as ``drift-edge
  check`` measures retention against (:func:`drift_edge.bench.worker.eager_classifier`);
- the x86 deploy-session logits of every artifact (:func:`drift_edge.runtime.load`): fp32 on the
  first ``parity_samples``, reduced precisions on all of them, with their x86 retention
  (:func:`drift_edge.retention.compare` at the bundle's tolerance).

``reference.json`` describes it (schema_version, kind, the x86 host record, the tolerance, per
export and artifact the array names, path, sha256, retention) and records the sha256 and size of
``reference.npz`` (``np.savez``, no object arrays), so the target can tell a bundle that changed in
transit. A held-out array two exports share (the same scenes) is stored once. The folder is
written in a staging folder and swapped into place (:func:`drift_edge.fileio.replace_dir`).
"""
from __future__ import annotations

import hashlib
import io
import os
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .crosscheck.bundle import (
    MAX_NPZ_BYTES,
    REFERENCE_JSON,
    REFERENCE_KIND,
    REFERENCE_NPZ,
    SCHEMA_VERSION,
)
from .errors import BadInput

#: fp32 artifacts are compared on this many samples by default (the emulated lane runs fp32 at ~0.5 s a sample)
PARITY_SAMPLES = 32
#: the profile whose accuracy budget gives the tolerance by default
DEFAULT_PROFILE = "ci-tiny"
#: the variant whose accuracy budget in the profile gives the tolerance
TOLERANCE_VARIANT = ("onnxruntime", "int8-static")


def tolerance_from_profile(name_or_path: str, preset: str) -> tuple[float, str]:
    """``(tolerance_pts, where it came from)``: the smallest ``max_drop_pts`` of the profile's
    accuracy budgets that name ``onnxruntime:int8-static``. BadInput where the profile is for
    another preset or has no such budget."""
    from .profiles import load_profile
    prof = load_profile(name_or_path)
    if prof.preset != preset:
        raise BadInput(f"profile {prof.name} is for preset {prof.preset}, not {preset}; give --profile for "
                       f"{preset} or --tolerance-pts")
    budgets = [b for b in prof.budgets if b.kind == "accuracy" and TOLERANCE_VARIANT in b.variants
               and b.max_drop_pts is not None]
    if not budgets:
        raise BadInput(f"profile {prof.name} has no accuracy budget naming {':'.join(TOLERANCE_VARIANT)}; give "
                       "--tolerance-pts")
    b = min(budgets, key=lambda b: b.max_drop_pts)
    return float(b.max_drop_pts), f"profile {prof.name}, budget {b.label!r} ({':'.join(TOLERANCE_VARIANT)})"


def _check_out(out: Path, force: bool) -> Path:
    """``out`` may be written (fileio.check_output_dir), and is not inside an export folder."""
    from .fileio import check_output_dir, refuse_inside_export
    refuse_inside_export(out, "--out")
    return check_output_dir(out, force=force, flag="--out")


def _array_name(arrays: dict, prefix: str, a: np.ndarray) -> str:
    """The name of ``a`` in the bundle: ``<prefix>.<12 hex of its sha256>``, stored once however
    many exports name it."""
    name = f"{prefix}.{hashlib.sha256(a.tobytes()).hexdigest()[:12]}"
    arrays.setdefault(name, a)
    return name


def _export_entry(export, root: Path, samples, parity_samples: int, tol: float, arrays: dict, log) -> dict:
    from .bench.worker import eager_classifier
    from .heldout import _logits, heldout_samples
    from .retention import compare
    from .runtime import load
    recs = [r for r in export.records if r.runtime == "onnxruntime" and r.has_file]
    x, y = heldout_samples(export.manifest)
    key = f"{export.preset}/{export.arch}"
    if samples is not None:
        if samples > len(y):
            raise BadInput(f"--samples {samples}: {key} has {len(y)} held-out samples")
        x, y = x[:samples], y[:samples]
    x, y = np.ascontiguousarray(x, np.float32), np.ascontiguousarray(y, np.int64)
    n, pn, c = len(y), min(parity_samples, len(y)), len(export.manifest["class_names"])
    t0 = time.perf_counter()
    ref = np.ascontiguousarray(_logits(eager_classifier(export.manifest_path, None), x), np.float32)
    if log:
        log(f"reference {key}: fp32 PyTorch on {n} held-out samples ({time.perf_counter() - t0:.1f} s)")
    stem = f"{export.preset}.{export.arch}"
    entry = {"preset": export.preset, "arch": export.arch,
             "manifest": export.manifest_path.relative_to(root).as_posix(),
             "class_names": list(export.manifest["class_names"]), "input_shape": export.input_shape,
             "n": n, "parity_n": pn, "x": _array_name(arrays, "x", x), "y": _array_name(arrays, "y", y),
             "reference_logits": f"{stem}.fp32-eager", "artifacts": []}
    arrays[entry["reference_logits"]] = ref
    for rec in recs:
        clf = load(export.manifest_path, runtime=rec.runtime, precision=rec.precision, allow_failed=True)
        t0 = time.perf_counter()
        rows = pn if rec.precision == "fp32" else n
        logits = np.ascontiguousarray(_logits(clf, x[:rows]), np.float32)
        a = {"path": rec.path, "runtime": rec.runtime, "precision": rec.precision, "status": rec.status,
             "sha256": clf.artifact.sha256, "n": rows, "logits": f"{stem}.{rec.runtime}.{rec.precision}"}
        arrays[a["logits"]] = logits
        said = f"{rows} samples"
        if rec.precision != "fp32":
            a["retention"] = compare(ref, logits, y, c, tolerance_pts=tol).to_dict()
            said += f", drop {a['retention']['drop_pts']:+.2f} pts ({a['retention']['verdict']})"
        entry["artifacts"].append(a)
        if log:
            log(f"reference {key} {rec.runtime}:{rec.precision}: {said} ({time.perf_counter() - t0:.1f} s)")
    return entry


def write_bundle(out, doc: dict, arrays: dict[str, np.ndarray], *, force: bool = False) -> Path:
    """``reference.npz`` (``np.savez`` of ``arrays``) and ``reference.json`` (``doc`` with the npz's
    sha256 and size under ``npz``) written in a staging folder swapped into ``out``. Returns ``out``."""
    from .fileio import atomic_write_bytes, atomic_write_json, replace_dir, staging_dir
    out = Path(out)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = buf.getvalue()
    if len(data) > MAX_NPZ_BYTES:
        raise BadInput(f"the bundle's arrays weigh {len(data) >> 20} MB, more than a target reads "
                       f"({MAX_NPZ_BYTES >> 20} MB); give --samples")
    doc = {**doc, "npz": {"file": REFERENCE_NPZ, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}}
    stage = staging_dir(out, kind="reference")
    try:
        atomic_write_bytes(stage / REFERENCE_NPZ, data)
        atomic_write_json(stage / REFERENCE_JSON, doc)
        replace_dir(stage, out, force=force, flag="--out")
    except BaseException:
        import shutil
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return out


def make_reference(exports, out, *, preset: str = "tiny", archs=None, samples: int | None = None,
                   parity_samples: int = PARITY_SAMPLES, tolerance_pts: float | None = None,
                   profile: str | None = None, force: bool = False, log=None) -> dict:
    """Write the reference bundle of the exports of ``preset`` (``archs``: all present when None)
    under ``exports`` to ``out`` (module docstring). The tolerance is ``tolerance_pts``, else the
    accuracy budget of ``profile`` (default :data:`DEFAULT_PROFILE`) naming onnxruntime:int8-static.
    Random-init exports are skipped (``log`` says so); BadInput where none is left. Returns a
    summary: ``out``, ``bytes`` (of reference.npz), ``seconds``, ``exports``, ``skipped``."""
    from . import __version__
    from .artifacts import find_exports
    from .hostinfo import host_info
    t_all = time.perf_counter()
    out = _check_out(Path(out), force)                     # before any work
    if samples is not None and samples < 1:
        raise BadInput(f"--samples must be >= 1, got {samples}")
    if parity_samples < 1:
        raise BadInput(f"--parity-samples must be >= 1, got {parity_samples}")
    if tolerance_pts is not None:
        tol, source = float(tolerance_pts), "--tolerance-pts"
    else:
        tol, source = tolerance_from_profile(profile or DEFAULT_PROFILE, preset)
    root = Path(os.path.abspath(exports))
    found = find_exports(root, preset, archs)
    skipped, todo = [], []
    for e in found:
        if e.weights == "random-init":
            skipped.append(f"{e.preset}/{e.arch}: random-init weights (no accuracy to retain), skipped")
        elif not any(r.runtime == "onnxruntime" and r.has_file for r in e.records):
            skipped.append(f"{e.preset}/{e.arch}: no ONNX Runtime artifact in its manifest, skipped")
        else:
            todo.append(e)
    for line in skipped:
        if log:
            log(line)
    if not todo:
        raise BadInput(f"no export of preset {preset} under {exports} has trained weights and an ONNX Runtime artifact "
                       f"({'; '.join(skipped)}); export a trained checkpoint first")
    arrays: dict[str, np.ndarray] = {}
    entries = [_export_entry(e, root, samples, parity_samples, tol, arrays, log) for e in todo]
    doc = {"schema_version": SCHEMA_VERSION, "kind": REFERENCE_KIND, "created": datetime.now(timezone.utc).isoformat(),
           "tool_version": __version__, "host": host_info(), "tolerance_pts": tol, "tolerance_source": source,
           "parity_samples": parity_samples, "exports": entries}
    write_bundle(out, doc, arrays, force=force)
    return {"out": out, "bytes": (out / REFERENCE_NPZ).stat().st_size, "seconds": time.perf_counter() - t_all,
            "exports": [f"{e['preset']}/{e['arch']}" for e in entries], "skipped": skipped,
            "artifacts": sum(len(e["artifacts"]) for e in entries), "tolerance_pts": tol, "tolerance_source": source}
