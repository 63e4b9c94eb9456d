"""``export_arch``: weights -> fp32 TorchScript and ONNX (validated) -> int8 variants -> manifest,
built in a staging directory and swapped in atomically."""
from __future__ import annotations

import importlib
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .. import catalog
from ..backends.base import ExportJob
from ..errors import BadInput, CheckFailed, InternalError, StorageError, storage_error, storage_message
from ..records import ArtifactRecord
from ..fileio import atomic_write_json, check_output_dir, publish, replace_dir, sha256_file, staging_dir
from .manifest import CHECKPOINT_NAME, build_manifest, metadata_json, model_metadata
from ..parity import edge_cases, failure_table, tolerance_for, validate_artifact, with_cases_subset

#: the built-in formats (drift_edge.catalog); a backend plugin adds its own (drift_edge.catalog.formats)
FORMATS = catalog.builtin_formats()
#: what ``drift-edge export`` writes without --formats (the catalog's ``default_format``; a C++
#: compile per model tied to this CPU's ISA, or a file for another CPU family, is opt-in)
DEFAULT_FORMATS = catalog.default_formats()
QUANT_MODES = ("dynamic", "static")
TRAINABLE_PRESETS = ("tiny", "edge")
#: held-out samples used for parity and accuracy (None: the whole held-out side, so retention can
#: resolve a fraction of a point: 2016 tiny, 2016 edge by default), and train samples for int8
#: calibration (never from the held-out side)
N_EVAL = {"tiny": None, "edge": None, "paper": 32}
#: random-init exports (latency work): parity needs far fewer samples than retention
N_EVAL_RANDOM = 64
N_CALIB = {"tiny": 64, "edge": 64, "paper": 32}
#: held-out samples the fp32 artifacts are validated on where the side is large (their parity with
#: eager is what is checked, to 1e-4; a full edge side of 2016 samples would cost about 200 s of
#: fp32 inference per DRIFT export on 2 cores): an evenly spread subset, recorded as
#: ``accuracy_n_samples``; None: the whole side
N_PARITY = {"edge": 256}
#: samples per batch of the eager reference and of chunked copies
EVAL_CHUNK = 64
RANDOM_INIT_BANNER = ("WARNING: exporting RANDOM-INIT (untrained) weights for {arch} ({preset}): "
                      "for latency work only, its predictions are meaningless; manifest weights='random-init'")


#: when the export in progress started (perf_counter): its progress lines say how long it has run
_STARTED: list[float] = []


def _say(progress: bool, msg: str, *, loud: bool = False) -> None:
    if progress or loud:
        at = f" [{time.perf_counter() - _STARTED[-1]:.0f} s]" if _STARTED and not loud else ""
        print(msg + at, file=sys.stderr if loud else sys.stdout, flush=True)


def parse_formats(formats) -> tuple[str, ...]:
    from ..catalog import formats as known_formats
    known = known_formats()
    items = [f.strip() for f in (formats.split(",") if isinstance(formats, str) else formats) if f.strip()]
    bad = [f for f in items if f not in known]
    if bad or not items:
        raise BadInput(f"unknown format(s) {', '.join(bad) or '(none)'}; valid: {', '.join(known)}")
    for b in catalog.built_for(items):
        for need in b.requires:
            if need not in items:
                raise BadInput(f"--formats {b.format} is built from the validated fp32 {need.upper()}: "
                               f"add {need} to --formats")
    return tuple(dict.fromkeys(items))


def parse_quantize(quantize) -> tuple[str, ...]:
    if quantize is None:
        return ()
    items = [q.strip() for q in (quantize.split(",") if isinstance(quantize, str) else quantize) if q.strip()]
    if items == ["none"] or not items:
        return ()
    bad = [q for q in items if q not in QUANT_MODES]
    if bad:
        raise BadInput(f"unknown quantisation mode(s) {', '.join(bad)}; valid: dynamic, static, none")
    return tuple(dict.fromkeys(items))


# ---------------------------------------------------------------- weights
def resolve_weights(arch: str, preset: str, *, checkpoint=None, random_init: bool = False,
                    checkpoints_root="checkpoints", progress: bool = True):
    """Return ``(model.eval(), weights, source_path | None, checkpoint_meta)``.

    Random weights are never used silently: only with ``random_init=True``, announced loudly."""
    from ..checkpoint import load_checkpoint
    from ..models import create_model

    if checkpoint is not None and random_init:
        raise BadInput("--checkpoint and --random-init are mutually exclusive")
    if random_init:
        _say(progress, RANDOM_INIT_BANNER.format(arch=arch, preset=preset), loud=True)
        with torch.random.fork_rng(devices=[]):  # deterministic, without touching the caller's RNG
            torch.manual_seed(0)
            model = create_model(arch, preset).eval()
        return model, "random-init", None, {}
    if checkpoint is None:
        try:
            from ..train import default_checkpoint_path, ensure_checkpoint
        except ImportError as e:
            raise BadInput(f"no checkpoint given and drift_edge.train is unavailable ({e}); "
                           "pass --checkpoint PATH or --random-init") from None
        path = Path(default_checkpoint_path(preset, arch, root=checkpoints_root))
        if not path.is_file():
            if preset not in TRAINABLE_PRESETS:
                raise BadInput(f"no checkpoint for {preset}/{arch} at {path}; run `drift-edge train "
                               f"--preset {preset} --arch {arch}`, pass --checkpoint PATH, or --random-init "
                               "for latency-only work")
            _say(True, f"no checkpoint for {preset}/{arch} at {path}: training one on synthetic data "
                       "first (drift_edge.train.ensure_checkpoint, seed 42)")
            path = Path(ensure_checkpoint(preset, arch, root=checkpoints_root, data="synthetic",
                                          progress=progress))
        checkpoint = path
    model, meta = load_checkpoint(checkpoint)
    cfg = model.config
    if cfg.arch != arch:
        raise BadInput(f"checkpoint {checkpoint} holds {cfg.arch}, not {arch}")
    if cfg.preset != preset:
        raise BadInput(f"checkpoint {checkpoint} is for preset {cfg.preset}, not {preset}")
    weights = meta.get("weights", "trained")
    if weights == "random-init":
        _say(progress, RANDOM_INIT_BANNER.format(arch=arch, preset=preset) + f" (from {checkpoint})", loud=True)
    return model.eval(), weights, Path(checkpoint), meta


# ---------------------------------------------------------------- data
def _spread(n_total: int, n: int) -> np.ndarray:
    if n_total <= n:
        return np.arange(n_total)
    return np.unique(np.linspace(0, n_total - 1, n).round().astype(int))


def load_eval_data(cfg, data: str, *, need_calib: bool, weights: str, train_info: dict | None = None):
    """Held-out (test split) samples for parity/accuracy, train samples for calibration and, on
    trained weights, the validation split for accuracy control.

    Returns ``(eval_x, eval_y, calib_x, calib_y, control, info)``: the calibration samples come from
    the training split, never the test split; ``control`` ``(x, y)`` is the checkpoint's validation
    split (its own sessions at edge, else the split training carved: samples the model was neither
    trained nor calibrated on, and not the held-out side that retention is reported on), OpenVINO's
    accuracy-control set; None for random-init weights. With random-init weights and no
    ``drift_edge.data`` module, uniform noise stands in (recorded as such in the manifest)."""
    preset = cfg.preset
    try:
        from ..data import load_split  # noqa: F401 - is drift_edge.data importable?
    except ImportError as e:
        if weights != "random-init" or need_calib:
            raise BadInput(f"held-out data needs drift_edge.data, which is unavailable ({e})") from None
        rng = np.random.default_rng(42)
        x = rng.uniform(0.0, 1.0, size=(16, cfg.n_bands, *cfg.input_size)).astype(np.float32)
        return x, None, None, None, None, {"data": "uniform-noise (drift_edge.data unavailable)", "split": None,
                                           "n_samples": int(len(x))}
    from ..data import checkpoint_split, load_split
    if weights == "random-init" and data == "synthetic" and not (train_info or {}).get("data_spec"):
        def side(split):   # small sides: only parity and calibration need them
            return load_split(data, cfg, split, n_samples=N_CALIB.get(preset, 32), n_test=N_EVAL_RANDOM)
    else:
        def side(split):   # the dataset the checkpoint was trained on
            return checkpoint_split(data, cfg, split, train_info)
    x, y, info = side("test")
    n_eval = N_EVAL.get(preset, 32)
    if n_eval is None or n_eval >= len(x):   # the whole side, as it is (no copy of a large held-out set)
        ex, ey = np.ascontiguousarray(x, np.float32), np.asarray(y).astype(np.int64)
    else:
        idx = _spread(len(x), n_eval)
        ex, ey = np.ascontiguousarray(x[idx], np.float32), np.asarray(y)[idx].astype(np.int64)
    cx = cy = control = None
    if need_calib:
        tx, ty, _ = side("train")
        pick = _spread(len(tx), N_CALIB.get(preset, 32))
        cx, cy = np.ascontiguousarray(tx[pick], np.float32), np.asarray(ty)[pick].astype(np.int64)
        if weights == "trained":
            qx, qy, _ = side("val")
            control = np.ascontiguousarray(qx, np.float32), np.asarray(qy).astype(np.int64)
    return ex, ey, cx, cy, control, {
        "data": str(data), "split": "test", "n_samples": int(len(ex)), "n_test_side": int(len(x)),
        "source": info.get("source"), "data_spec": info.get("spec"), "n_calib": None if cx is None else int(len(cx)),
        "calibration_split": "train", "n_accuracy_control": None if control is None else int(len(control[1])),
        "accuracy_control_split": None if control is None else "val"}


def _with_cases(cases: np.ndarray, ex: np.ndarray) -> np.ndarray:
    """The validation inputs: edge cases first, then the held-out samples, in one array
    (file-backed when large, :func:`drift_edge.data.backing.allocate`), filled chunk by chunk."""
    from ..data.backing import allocate
    vx = allocate((len(cases) + len(ex),) + tuple(ex.shape[1:]))
    vx[:len(cases)] = cases
    for i in range(0, len(ex), EVAL_CHUNK):
        vx[len(cases) + i:len(cases) + i + EVAL_CHUNK] = ex[i:i + EVAL_CHUNK]
    return vx


def _reference_logits(model, vx: np.ndarray, progress: bool, arch: str) -> np.ndarray:
    """Eager fp32 logits of ``vx``, batch by batch (a whole held-out side in one forward pass
    would need gigabytes of activations at the edge size)."""
    t0 = time.perf_counter()
    out = []
    with torch.no_grad():
        for i in range(0, len(vx), EVAL_CHUNK):
            out.append(model(torch.from_numpy(np.ascontiguousarray(vx[i:i + EVAL_CHUNK]))).numpy())
    if len(vx) > 4 * EVAL_CHUNK:
        _say(progress, f"  {arch}: eager fp32 reference on {len(vx)} samples in {time.perf_counter() - t0:.0f} s")
    return np.concatenate(out)


def _parity_set(preset: str, vx, ref, names, n_cases: int, ey):
    """What the fp32 artifacts are validated on: everything, or (``N_PARITY``) the edge cases and
    an evenly spread subset of the held-out side: ``(x, ref, names, ref_eval, ey, subset)``,
    ``subset`` the held-out indices (None: all). The int8 and bf16 variants are judged on the
    whole side."""
    n_eval = len(vx) - n_cases
    n = N_PARITY.get(preset)
    if n is None or n >= n_eval:
        return vx, ref, names, ref[n_cases:], ey, None
    pick = _spread(n_eval, n)
    px, pref, pnames, pey = with_cases_subset(vx, ref, names, n_cases, ey, pick)
    return px, pref, pnames, ref[n_cases:][pick], pey, pick


# ---------------------------------------------------------------- one architecture
def export_arch(arch: str, preset: str = "tiny", out="exports", *, checkpoint=None,
                formats=DEFAULT_FORMATS, quantize=QUANT_MODES, random_init: bool = False,
                opset: int | None = None, data: str = "synthetic", progress: bool = True,
                checkpoints_root="checkpoints", force: bool = False, ort_activation: str = "auto") -> dict:
    """Export one architecture to ``<out>/<preset>/<arch>/`` and return its manifest.

    Every fp32 artifact is validated against eager PyTorch (held-out samples + edge cases, batch
    1, 2, 7); a failure raises ``CheckFailed`` with a table and leaves any previous export intact."""
    _STARTED.append(time.perf_counter())
    try:
        return _export_arch(arch, preset, out, checkpoint=checkpoint, formats=formats, quantize=quantize,
                            random_init=random_init, opset=opset, data=data, progress=progress,
                            checkpoints_root=checkpoints_root, force=force, ort_activation=ort_activation)
    finally:
        _STARTED.pop()


def _export_arch(arch, preset, out, *, checkpoint, formats, quantize, random_init, opset, data, progress,
                 checkpoints_root, force, ort_activation) -> dict:
    from ..checkpoint import library_versions, save_checkpoint
    from ..complexity import count_gflops, count_params
    from ..hostinfo import isa_record
    from ..models import get_preset, resolve_archs

    get_preset(preset)
    if resolve_archs(arch) != [arch]:
        raise BadInput(f"export_arch exports one architecture, got {arch!r}")
    formats, modes = parse_formats(formats), parse_quantize(quantize)
    backends = catalog.built_for(formats)
    for b in backends if modes else ():
        for need in b.int8_requires:
            if need not in formats:
                raise BadInput(f"int8 variants of {b.format} are built from the fp32 {need.upper()} export: "
                               f"add {need} to --formats or pass --quantize none")
    final = Path(out) / preset / arch
    check_output_dir(final, force=force, flag="--out")   # before any training or export work
    if any(b.runs_code for b in backends):
        from ..trust import load_key
        load_key()                                       # a key drift-edge will not use: refused before any work
    model, weights, source, ck_meta = resolve_weights(arch, preset, checkpoint=checkpoint, random_init=random_init,
                                                      checkpoints_root=checkpoints_root, progress=progress)
    cfg = model.config
    ex, ey, cx, cy, control, eval_info = load_eval_data(cfg, data, need_calib=bool(modes), weights=weights,
                                                        train_info=ck_meta.get("train_info"))
    cases, case_names = edge_cases(cfg.n_bands, cfg.input_size)
    vx = _with_cases(cases, ex)
    ex = vx[len(cases):]
    names = case_names + [f"test[{i}]" for i in range(len(ex))]
    ref = _reference_logits(model, vx, progress, arch)
    ref_eval = ref[len(cases):]
    # fp32 artifacts: parity on the edge cases and (large held-out sides) an evenly spread subset
    par_x, par_ref, par_names, par_ref_eval, par_ey, par_idx = _parity_set(preset, vx, ref, names, len(cases), ey)
    trained = weights == "trained" and ey is not None
    if trained:
        from ..metrics import accuracy, macro_f1
        pred = ref_eval.argmax(1)
        eval_info.update(accuracy=accuracy(ey, pred), f1=macro_f1(ey, pred, cfg.num_classes))
    else:
        eval_info.update(accuracy=None, f1=None)
    eval_info["edge_cases"] = case_names
    params, gflops = count_params(model), round(count_gflops(model, cfg.input_shape), 6)
    meta = model_metadata(model, weights=weights, params=params, gflops=gflops)
    embedded_meta = {**meta, "precision": "fp32"}
    meta_s = metadata_json(embedded_meta)
    tol = tolerance_for(preset)

    stage = staging_dir(final, kind="export")
    try:
        ck_path = stage / CHECKPOINT_NAME
        if source is not None and source.suffix == ".safetensors":
            shutil.copyfile(source, ck_path)
        else:
            save_checkpoint(ck_path, model, metrics=ck_meta.get("metrics"), train_info=ck_meta.get("train_info"),
                            weights=weights)
        checkpoint_rec = {"path": CHECKPOINT_NAME, "sha256": sha256_file(ck_path),
                          "bytes": ck_path.stat().st_size, "source": str(source) if source else None}
        if weights == "trained":
            from ..train import training_summary
            checkpoint_rec["training"] = training_summary(ck_meta.get("train_info"))
        job = ExportJob(arch=arch, preset=preset, stage=stage, model=model, example=torch.from_numpy(vx[:2].copy()),
                        metadata=embedded_meta, metadata_json=meta_s, weights=weights, val_x=vx, val_ref=ref,
                        val_names=names, n_cases=len(cases), eval_y=ey, num_classes=cfg.num_classes, tolerance=tol,
                        parity_subset=par_idx, calib_x=cx, calib_y=cy, control=control, modes=modes,
                        formats=formats, options={"opset": opset, "ort_activation": ort_activation},
                        progress=progress, say=lambda msg: _say(progress, msg))
        parity = _Parity(par_x, par_ref, par_names, par_ref_eval, par_ey, par_idx)
        builders = [(b, importlib.import_module(b.build_module)) for b in backends]
        artifacts, failures = [], []
        for b, builder in builders:                  # fp32: export, validate through the file session
            if hasattr(builder, "fp32"):             # derived from another format's file (OpenVINO)
                recs = builder.fp32(job)
                failures += [{"arch": arch, "artifact": f"{r['path']} ({b.runtime})", **f}
                             for r in recs if r["precision"] == "fp32" and r["status"] == "failed-validation"
                             for f in (r.get("failures") or [{"batch": "-", "sample": "-", "error": "parity failed"}])]
            else:
                recs = [_fp32_artifact(job, b, builder, parity)]
                failures += [{"arch": arch, "artifact": r["path"], **f} for r in recs for f in r.pop("_failures", [])]
            artifacts += recs
        if failures:
            raise CheckFailed(f"{arch} ({preset}): fp32 artifacts disagree with eager PyTorch "
                              f"(tolerance {tol}):\n" + failure_table(failures))
        for b, builder in builders if modes else ():  # int8: each backend's stages along the one ladder
            if getattr(builder, "int8", None) is not None:
                for r in builder.int8(job):
                    _say(progress, f"  {arch}: {r['path']} {b.runtime} {r['precision']} {r.get('status')}"
                         + (f" ({r.get('reason') or r.get('error')})" if r.get("status") in ("skipped", "failed")
                            else ""))
                    artifacts.append(r)
        describe = {b.runtime: getattr(builder, "describe", None) for b, builder in builders}
        for rec in artifacts:
            if describe.get(rec["runtime"]) is not None and rec.get("sha256"):
                rec.update(describe[rec["runtime"]](stage / rec["path"]))
        _sign_code(artifacts, progress, {**meta, "checkpoint": checkpoint_rec})
        records = [ArtifactRecord.from_producer(r, weights=weights) for r in artifacts]   # the one place
        manifest = build_manifest(meta, checkpoint=checkpoint_rec, eval_info=eval_info,
                                  artifacts=[r.to_dict() for r in records], host_isa=isa_record(),
                                  exported_with=library_versions())
        atomic_write_json(stage / "manifest.json", manifest)
        _reopen(stage)
        publish(stage, tree=True)
        _keep_what_the_old_export_has(final, manifest)
        replace_dir(stage, final, force=force)
    except BaseException as e:
        shutil.rmtree(stage, ignore_errors=True)
        se = storage_error(e)
        if se is not None and not isinstance(e, StorageError):
            raise StorageError(storage_message(se, final, stage)) from e
        raise
    _say(progress, f"  {arch}: wrote {final / 'manifest.json'}")
    return manifest


def _validated(rec: dict, path: Path, run, vx, ref, tol, names, ref_eval, n_cases, ey, num_classes) -> dict:
    """Fill ``rec`` with what validating ``path`` through ``run`` (its session) against eager gave:
    parity, accuracy, status, sha256 and size, the failures (popped by the caller). Returns the
    parity result."""
    par = validate_artifact(run, vx, ref, tol, names)
    rec.update(_artifact_accuracy(ref_eval, par["logits"], n_cases, ey, num_classes))
    rec["status"] = "ok" if par["ok"] else "failed-validation"
    rec["parity"] = {k: par[k] for k in ("max_abs", "max_rel", "top1_agreement", "ties", "batches",
                                         "n_samples", "tolerance", "per_batch")}
    rec["sha256"], rec["bytes"] = sha256_file(path), path.stat().st_size
    rec["_failures"] = par["failures"]
    return par


@dataclass(frozen=True, eq=False)
class _Parity:
    """What the fp32 artifacts are validated on (:func:`_parity_set`): inputs, eager logits, names,
    the held-out part of the logits, labels, and the held-out indices (None: all)."""
    x: np.ndarray
    ref: np.ndarray
    names: list
    ref_eval: np.ndarray
    ey: np.ndarray | None
    subset: np.ndarray | None


def _fp32_artifact(job: ExportJob, backend, builder, parity: _Parity) -> dict:
    """One backend's fp32 artifact: its ``export_fp32`` writes the file, its ``read_metadata``
    must give back the metadata embedded, and its ``file_session`` (the options that deploy) runs
    it against eager (parity, accuracy, sha256). A host that cannot build it: the backend's skip
    (or failure) record, no file."""
    path = job.stage / backend.artifacts["fp32"]
    _say(job.progress, f"  {job.arch}: exporting {backend.format} fp32 -> {path.name}")
    extra = dict(builder.export_fp32(job, path) or {})
    rec = {"path": path.name, "runtime": backend.runtime, "precision": "fp32", **extra}
    if rec.get("status") in ("skipped", "failed") and not path.is_file():   # not buildable here, or it broke
        _say(job.progress, f"  {job.arch}: {path.name} {rec['status']}: {rec.get('reason') or rec.get('error')}")
        return rec
    if not path.is_file():
        raise InternalError(f"backend {backend.runtime}: export_fp32 wrote no {path.name}")
    if builder.read_metadata(path) != job.metadata_json:
        raise CheckFailed(f"{job.arch}: {path.name} lost its embedded metadata on reload")
    par = _validated(rec, path, builder.file_session(path).run, parity.x, parity.ref, job.tolerance, parity.names,
                     parity.ref_eval, job.n_cases, parity.ey, job.num_classes)
    if parity.subset is not None:
        rec["accuracy_n_samples"] = int(len(parity.subset))
    _say(job.progress, f"  {job.arch}: {path.name} {rec['status']}: max_abs {_fmt(par['max_abs'])}, "
                       f"max_rel {_fmt(par['max_rel'])}, top-1 {par['top1_agreement']:.3f}, {rec['bytes']:,} bytes")
    return rec


def _keep_what_the_old_export_has(final: Path, manifest: dict) -> None:
    """An export missing a variant that was asked for never replaces one that has it: where a
    variant of the new export failed to build (no file) and the export in place has that variant
    with a file, the old one stays and the export stops (exit 3, the variant's error named)."""
    old_path = final / "manifest.json"
    if not old_path.is_file():
        return
    try:
        old = json.loads(old_path.read_text(encoding="utf-8"))
        have = {(a.get("runtime"), a.get("precision")) for a in old.get("artifacts", []) if a.get("sha256")}
    except (OSError, ValueError, AttributeError, TypeError):
        return                                  # not readable: nothing it has can be lost
    lost = [a for a in manifest["artifacts"] if a.get("status") == "failed" and not a.get("sha256")
            and (a["runtime"], a["precision"]) in have]
    if lost:
        raise InternalError(f"{final}: not replaced: the new export could not build "
                            + "; ".join(f"{a['runtime']}:{a['precision']} ({a.get('error') or 'failed'})" for a in lost)
                            + ", which the export in place has; it is left as it was")


def _sign_code(artifacts: list[dict], progress: bool, export: dict) -> None:
    """Sign every record of a runtime whose files are code (``catalog.runs_code``) with this
    installation's key (drift_edge.trust) for ``export`` (the manifest being built: preset, arch,
    weights, checkpoint), so they load without
    --trust-code here, in this export, and nowhere else."""
    from ..catalog import runs_code
    from ..trust import key_path, sign
    unsigned = []
    for rec in artifacts:
        if runs_code(rec["runtime"]) and rec.get("sha256"):
            sig = sign(rec, export)
            if sig is None:
                unsigned.append(rec["path"])
            else:
                rec["signature"] = sig
    if unsigned:
        _say(True, f"note: the signing key {key_path()} cannot be written; {', '.join(unsigned)} are unsigned "
                   "and load only with --trust-code (drift_edge.trust)")


def _reopen(stage: Path) -> None:
    """Read the staged export back the way every consumer will (drift_edge.artifacts: schema,
    containment, sha256), so an export that its own loader would refuse is never published."""
    from ..artifacts import open_export
    from ..trust import why_not_made_here
    export = open_export(stage)
    for rec in export.records:
        if rec.has_file:
            export.verify(rec)
        if rec.extra("signature") is not None:
            why = why_not_made_here(rec, export)
            if why is not None:
                raise InternalError(f"{stage / rec.path}: the signature the export wrote does not verify ({why})")
    export.checkpoint()


def _artifact_accuracy(ref_eval, logits, n_cases, ey, num_classes) -> dict:
    """The artifact's retention against eager, as measured: random-init weights are redacted once,
    by the record (drift_edge.records.ArtifactRecord.from_producer), not here."""
    if logits is None or ey is None:
        return {"accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None, "logit_cosine": None}
    from ..retention import retention
    r = retention(ref_eval, logits[n_cases:], ey, num_classes)
    r.pop("n_samples", None)
    return r


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2e}"
