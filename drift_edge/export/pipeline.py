"""``export_arch``: weights -> fp32 TorchScript and ONNX (validated) -> int8 variants -> manifest,
built in a staging directory and swapped in atomically."""
from __future__ import annotations

import importlib
import json
import shutil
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
from ..parity import edge_cases, failure_table, tolerance_for, validate_artifact
from .evalset import load_eval_data, parity_set, reference_logits, with_cases
from .options import DEFAULT_FORMATS, QUANT_MODES, parse_formats, parse_quantize
from .progress import STARTED, say
from .weights import resolve_weights


# ---------------------------------------------------------------- one architecture
def export_arch(arch: str, preset: str = "tiny", out="exports", *, checkpoint=None,
                formats=DEFAULT_FORMATS, quantize=QUANT_MODES, random_init: bool = False,
                opset: int | None = None, data: str = "synthetic", progress: bool = True,
                checkpoints_root="checkpoints", force: bool = False, ort_activation: str = "auto") -> dict:
    """Export one architecture to ``<out>/<preset>/<arch>/`` and return its manifest.

    Every fp32 artifact is validated against eager PyTorch (held-out samples + edge cases, batch
    1, 2, 7); a failure raises ``CheckFailed`` with a table and leaves any previous export intact."""
    STARTED.append(time.perf_counter())
    try:
        return _export_arch(arch, preset, out, checkpoint=checkpoint, formats=formats, quantize=quantize,
                            random_init=random_init, opset=opset, data=data, progress=progress,
                            checkpoints_root=checkpoints_root, force=force, ort_activation=ort_activation)
    finally:
        STARTED.pop()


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
    vx = with_cases(cases, ex)
    ex = vx[len(cases):]
    names = case_names + [f"test[{i}]" for i in range(len(ex))]
    ref = reference_logits(model, vx, progress, arch)
    ref_eval = ref[len(cases):]
    # fp32 artifacts: parity on the edge cases and (large held-out sides) an evenly spread subset
    par_x, par_ref, par_names, par_ref_eval, par_ey, par_idx = parity_set(preset, vx, ref, names, len(cases), ey)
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
                        progress=progress, say=lambda msg: say(progress, msg))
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
                    say(progress, f"  {arch}: {r['path']} {b.runtime} {r['precision']} {r.get('status')}"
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
    say(progress, f"  {arch}: wrote {final / 'manifest.json'}")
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
    say(job.progress, f"  {job.arch}: exporting {backend.format} fp32 -> {path.name}")
    extra = dict(builder.export_fp32(job, path) or {})
    rec = {"path": path.name, "runtime": backend.runtime, "precision": "fp32", **extra}
    if rec.get("status") in ("skipped", "failed") and not path.is_file():   # not buildable here, or it broke
        say(job.progress, f"  {job.arch}: {path.name} {rec['status']}: {rec.get('reason') or rec.get('error')}")
        return rec
    if not path.is_file():
        raise InternalError(f"backend {backend.runtime}: export_fp32 wrote no {path.name}")
    if builder.read_metadata(path) != job.metadata_json:
        raise CheckFailed(f"{job.arch}: {path.name} lost its embedded metadata on reload")
    par = _validated(rec, path, builder.file_session(path).run, parity.x, parity.ref, job.tolerance, parity.names,
                     parity.ref_eval, job.n_cases, parity.ey, job.num_classes)
    if parity.subset is not None:
        rec["accuracy_n_samples"] = int(len(parity.subset))
    say(job.progress, f"  {job.arch}: {path.name} {rec['status']}: max_abs {_fmt(par['max_abs'])}, "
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
        say(True, f"note: the signing key {key_path()} cannot be written; {', '.join(unsigned)} are unsigned "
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
