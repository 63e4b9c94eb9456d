"""OpenVINO's build verbs (:class:`drift_edge.backends.base.Builder`) and ``openvino_variants``:
the OpenVINO artifacts of one export and their manifest records.

From the validated fp32 ONNX (the IR written by ``drift_edge.backends.openvino.export``):
``model.xml``/``.bin`` (fp32 weights), recorded twice, as ``fp32`` (compiled with
``INFERENCE_PRECISION_HINT=f32``, held to the same parity tolerance as ONNX) and as ``bf16`` (the
same file compiled with the hint ``bf16`` where the host has it, judged by accuracy retention like
any reduced precision); and ``model.int8-static.xml``/``.bin`` (NNCF post-training int8, along the
one fallback ladder: :mod:`.int8`). Records have the shape of the export
pipeline's and of ``onnxruntime.variants``' (``path``, ``runtime``, ``precision``, ``sha256``, ``bytes``, ``status``,
``parity``, ``accuracy``, ``f1``, ``accuracy_delta``, ``top1_agreement``, ``logit_cosine``,
``int8_mac_share``) plus ``companions`` (the ``.bin``: path, sha256, bytes), ``openvino``
(versions, hint, the execution precision and properties read back from the compiled model) and,
for int8, ``nncf`` (version, settings, calibration count, ignored ops, FakeQuantize count, time).

Where OpenVINO cannot run, every record is ``status: "skipped"`` with ``reason``; an exception
in one variant gives ``status: "failed"`` with ``error`` and the others go on.
"""
from __future__ import annotations

import traceback
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ...batching import run_batched
from .availability import RUNTIME, openvino_available, reason_of, skip_record, versions
from .compiled import PRECISIONS, Unsupported, bf16_supported, compile_ir
from .export import export_ir
from .ir import IR_NAMES, bin_path
from ...records import NOT_APPLIED, tolerance_field
from ...errors import BadInput, storage_error
from ...fileio import sha256_file
from ...quantize.ladder import RANDOM_NOTE, tolerance_status
from .int8 import nncf_int8
#: precision of an int8 IR's non-quantised layers (front end, pooling, eltwise glue). Measured on a
#: Sapphire-Rapids-class Xeon (edge DRIFT, batch 1): bf16 is 8-14 % faster than f32 at equal accuracy
#: and logit cosine; hosts without bf16 fall back to f32 (recorded as ``int8_float_precision``).
INT8_FLOAT_PRECISION = "bf16"


@dataclass(frozen=True, eq=False)
class OvJob:
    """What every OpenVINO variant of one export reads (was a 16-key dict): the folder, the
    embedded metadata, the validation inputs and their eager logits (``n_cases`` edge cases
    first), the fp32 parity tolerance, labels, class count, whether accuracies are judged
    (``trained``) and within which ``tolerance_pts``, the thread count, OpenVINO's versions, the
    held-out count and the held-out indices the fp32 IR is validated on (``fp32_subset``)."""
    out_dir: Path
    metadata: dict
    val_x: np.ndarray
    val_ref: np.ndarray
    tolerance: dict
    val_names: list | None
    n_cases: int
    eval_y: np.ndarray | None
    num_classes: int
    trained: bool
    weights: str
    tolerance_pts: float
    threads: int | None
    ver: dict
    n_eval: int
    fp32_subset: np.ndarray | None = None


def _companions(xml: Path) -> list[dict]:
    b = bin_path(xml)
    return [{"path": b.name, "sha256": sha256_file(b), "bytes": b.stat().st_size}]


def _ov_block(c, ver: dict) -> dict:
    rec = c.record()
    return {"version": ver.get("openvino"), "telemetry_version": ver.get("openvino-telemetry"), **rec}


def _retention(ref_eval, logits_eval, eval_y, num_classes, tolerance_pts: float | None = None) -> dict:
    """The variant's retention against fp32, as measured: random-init weights are redacted once,
    by the record (drift_edge.records.ArtifactRecord.from_producer), not here."""
    from ...retention import retention
    if eval_y is None:
        from ...metrics import logit_cosine
        return {"accuracy": None, "f1": None, "accuracy_delta": None,
                "top1_agreement": float((np.asarray(ref_eval).argmax(1) == np.asarray(logits_eval).argmax(1)).mean()),
                "logit_cosine": logit_cosine(ref_eval, logits_eval)}
    r = retention(ref_eval, logits_eval, eval_y, num_classes, tolerance_pts=tolerance_pts)
    r.pop("n_samples", None)
    r["retention"] = r.pop("stats")
    return r


def _base(path: str, precision: str, weights: str, n_samples: int, tolerance_pts: float) -> dict:
    return {"path": path, "runtime": RUNTIME, "precision": precision, "sha256": None, "bytes": None, "status": None,
            "parity": None, "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None,
            "logit_cosine": None, "int8_mac_share": None, "companions": [], "n_samples": int(n_samples),
            "weights": weights,
            "tolerance": tolerance_field(weights == "trained", tolerance_pts)}


def openvino_variants(onnx_fp32, out_dir, *, metadata: dict, val_x: np.ndarray, val_ref: np.ndarray,
                      tolerance: dict, val_names: list[str] | None = None, n_cases: int = 0,
                      eval_y: np.ndarray | None = None, num_classes: int | None = None,
                      calib_x: np.ndarray | None = None, weights: str = "random-init",
                      tolerance_pts: float = 1.0, precisions=PRECISIONS, settings=None,
                      int8_float_precision: str = INT8_FLOAT_PRECISION, threads: int | None = None,
                      accuracy_aware: bool = True, control_x: np.ndarray | None = None,
                      control_y: np.ndarray | None = None, fp32_subset: np.ndarray | None = None) -> list[dict]:
    """Write the OpenVINO artifacts into ``out_dir`` and return one record per precision.

    ``val_x``/``val_ref``: the pipeline's validation inputs (edge cases first, ``n_cases`` of them,
    then held-out samples) and their eager fp32 logits; ``tolerance`` the fp32 parity tolerance
    (``validate.tolerance_for(preset)``); ``eval_y`` the held-out labels (None: agreement only).
    ``calib_x``: calibration samples for int8 (the ones the other runtimes use). ``settings``:
    ``NNCFSettings`` (default: float front end, CPU target). On trained weights an int8 IR that
    loses more than ``tolerance_pts`` accuracy points is rebuilt with
    ``nncf.quantize_with_accuracy_control`` on ``control_x``/``control_y`` (default: the held-out
    samples, which makes its reported accuracy optimistic; pass a separate split where there is one).
    ``fp32_subset``: held-out indices the fp32 IR is validated on (with the edge cases; default all).
    """
    precisions = tuple(precisions)
    bad = [p for p in precisions if p not in PRECISIONS]
    if bad:
        raise BadInput(f"unknown OpenVINO precision(s) {bad}; valid: {', '.join(PRECISIONS)}")
    out_dir = Path(out_dir)
    val_x = np.ascontiguousarray(val_x, dtype=np.float32)
    val_ref = np.asarray(val_ref, dtype=np.float32)
    n_eval = len(val_x) - int(n_cases)
    trained = weights == "trained" and eval_y is not None
    num_classes = int(num_classes or val_ref.shape[1])
    names = {"fp32": IR_NAMES["fp32"], "bf16": IR_NAMES["fp32"], "int8-static": IR_NAMES["int8-static"]}
    ok, reason = openvino_available()
    if not ok:
        return [skip_record(names[p], p, reason) for p in precisions]
    ver = versions()
    job = OvJob(out_dir=out_dir, metadata=dict(metadata), val_x=val_x, val_ref=val_ref, tolerance=dict(tolerance),
                val_names=val_names, n_cases=int(n_cases), eval_y=eval_y, num_classes=num_classes, trained=trained,
                weights=weights, tolerance_pts=float(tolerance_pts), threads=threads, ver=ver, n_eval=n_eval,
                fp32_subset=fp32_subset)
    fp32_xml = out_dir / IR_NAMES["fp32"]
    try:
        fp32_model = export_ir(onnx_fp32, fp32_xml, metadata)
    except Exception as exc:  # noqa: BLE001
        if storage_error(exc) is not None:   # a full or failing disk stops the export
            raise
        return [_failed(_base(names[p], p, weights, n_eval, tolerance_pts), exc) for p in precisions]
    records = _variants(job, fp32_model, precisions, calib_x=calib_x, settings=settings,
                        int8_float_precision=int8_float_precision, accuracy_aware=accuracy_aware,
                        control_x=control_x, control_y=control_y)
    if not {"fp32", "bf16"} & set(precisions):  # the float IR was only the int8 input
        for f in (fp32_xml, bin_path(fp32_xml)):
            f.unlink(missing_ok=True)
    return records


def _variants(job: OvJob, fp32_model, precisions, *, calib_x=None, settings=None,
              int8_float_precision: str = INT8_FLOAT_PRECISION, accuracy_aware: bool = True,
              control_x=None, control_y=None) -> list[dict]:
    """One record per precision of the converted IR ``fp32_model`` (``model.xml`` in the job's folder)."""
    names = {"fp32": IR_NAMES["fp32"], "bf16": IR_NAMES["fp32"], "int8-static": IR_NAMES["int8-static"]}
    fp32_xml = job.out_dir / IR_NAMES["fp32"]
    records = []
    for p in precisions:
        rec = _base(names[p], p, job.weights, job.n_eval, job.tolerance_pts)
        try:
            if p == "fp32":
                rec = _fp32(rec, fp32_xml, job)
            elif p == "bf16":
                rec = _bf16(rec, fp32_xml, job)
            else:
                rec = _int8(rec, fp32_model, calib_x, settings, int8_float_precision, accuracy_aware,
                            control_x, control_y, job)
        except Unsupported as exc:
            rec = skip_record(rec["path"], p, exc.reason)
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            rec = _failed(rec, exc)
        records.append(rec)
    return records


def _failed(rec: dict, exc: BaseException) -> dict:
    rec["status"] = "failed"
    rec["error"] = f"{type(exc).__name__}: {reason_of(exc, 500)}"   # the reason, not core.cpp:105 (traceback below)
    rec["traceback"] = traceback.format_exc(limit=6)
    return rec


def _finish(rec: dict, xml: Path, c, job: OvJob, logits_eval) -> dict:
    rec.update(_retention(job.val_ref[job.n_cases:], logits_eval, job.eval_y, job.num_classes, job.tolerance_pts))
    rec["sha256"], rec["bytes"] = sha256_file(xml), xml.stat().st_size
    rec["companions"] = _companions(xml)
    rec["openvino"] = _ov_block(c, job.ver)
    return rec


def _parity_job(job: OvJob) -> OvJob:
    """``job`` restricted to the edge cases and ``job.fp32_subset`` of the held-out samples."""
    from ...parity import with_cases_subset
    pick = job.fp32_subset
    if pick is None:
        return job
    x, ref, names, y = with_cases_subset(job.val_x, job.val_ref, job.val_names, job.n_cases,
                                         job.eval_y, pick)
    return replace(job, val_x=x, val_ref=ref, val_names=names, eval_y=y, n_eval=int(len(pick)))


def _fp32(rec: dict, xml: Path, job: OvJob) -> dict:
    from ...parity import validate_artifact
    job = _parity_job(job)
    if job.fp32_subset is not None:
        rec["accuracy_n_samples"] = rec["n_samples"] = job.n_eval
    c = compile_ir(xml, threads=job.threads, precision="fp32")
    par = validate_artifact(c, job.val_x, job.val_ref, job.tolerance, job.val_names)
    rec["parity"] = {k: par[k] for k in ("max_abs", "max_rel", "top1_agreement", "ties", "batches", "n_samples",
                                         "tolerance", "per_batch")}
    if par["logits"] is None:  # the runtime failed at every batch size
        rec["sha256"], rec["bytes"], rec["companions"] = sha256_file(xml), xml.stat().st_size, _companions(xml)
        rec["openvino"] = _ov_block(c, job.ver)
    else:
        rec = _finish(rec, xml, c, job, par["logits"][job.n_cases:])
    rec["status"] = "ok" if par["ok"] else "failed-validation"
    if par["failures"]:
        rec["failures"] = par["failures"][:20]
    rec["int8_mac_share"] = 0.0
    return rec


def _reduced(rec: dict, xml: Path, c, job: OvJob) -> dict:
    """Shared by bf16 and int8: parity figures for information, accuracy retention decides."""
    from ...parity import compare
    out = run_batched(c, job.val_x, 7)
    cmp = compare(job.val_ref, out, job.tolerance)
    rec["parity"] = {"max_abs": cmp["max_abs"], "max_rel": cmp["max_rel"], "top1_agreement": cmp["top1_agreement"],
                     "ties": cmp["ties"], "batches": [7], "n_samples": len(out), "tolerance": NOT_APPLIED,
                     "edge_case_top1_agreement": (float((out[:job.n_cases].argmax(1) ==
                                                         job.val_ref[:job.n_cases].argmax(1)).mean())
                                                  if job.n_cases else None)}
    rec = _finish(rec, xml, c, job, out[job.n_cases:])
    if not job.trained:
        rec["status"], rec["accuracy_note"] = "ok", RANDOM_NOTE
    else:
        rec["status"], failure = tolerance_status(rec["retention"], job.tolerance_pts)
        if failure:
            rec["failure"] = failure
    return rec


def _bf16(rec: dict, xml: Path, job: OvJob) -> dict:
    ok, reason = bf16_supported()
    if not ok:
        raise Unsupported(reason)
    c = compile_ir(xml, threads=job.threads, precision="bf16")
    rec = _reduced(rec, xml, c, job)
    rec["int8_mac_share"] = 0.0
    rec["compile_precision"] = "bf16"   # the same IR as fp32; only the compile hint differs
    return rec


def _int8(rec, fp32_model, calib_x, settings, float_precision, accuracy_aware, control_x, control_y, job: OvJob) -> dict:
    """NNCF int8 of the fp32 IR along the one ladder (:mod:`.int8`), each
    attempt measured as a reduced precision (:func:`_reduced`); NNCF's accuracy control runs on
    ``control_x``/``control_y`` (default: the held-out samples)."""
    cx = control_x if control_x is not None else job.val_x[job.n_cases:]
    cy = control_y if control_y is not None else job.eval_y
    return nncf_int8(rec, fp32_model, calib_x, settings, float_precision, accuracy_aware, (cx, cy), job,
                     evaluate=lambda r, xml, c: _reduced(r, xml, c, job))


# ----------------------------------------------------------------------------- the Builder verbs
RUNTIME_FORMAT_SOURCE = "model.onnx"     # the validated fp32 ONNX the IR is converted from
_MEMO = "openvino.fp32_model"            # the converted IR, from the fp32 phase to the int8 one


def _job_of(job) -> OvJob:
    """The OpenVINO view of an export job (:class:`drift_edge.backends.base.ExportJob`)."""
    val_x = np.ascontiguousarray(job.val_x, dtype=np.float32)
    val_ref = np.asarray(job.val_ref, dtype=np.float32)
    return OvJob(out_dir=Path(job.stage), metadata=dict(job.metadata), val_x=val_x, val_ref=val_ref,
                 tolerance=dict(job.tolerance), val_names=job.val_names, n_cases=int(job.n_cases),
                 eval_y=job.eval_y, num_classes=int(job.num_classes or val_ref.shape[1]), trained=job.trained,
                 weights=job.weights, tolerance_pts=1.0, threads=None, ver=versions(),
                 n_eval=len(val_x) - int(job.n_cases), fp32_subset=job.parity_subset)


def _converted(job, ov: OvJob, precisions) -> tuple[object | None, list[dict]]:
    """The IR converted from the job's validated ONNX (once per export), or the failed records."""
    if _MEMO in job.memo:
        return job.memo[_MEMO], []
    try:
        model = export_ir(Path(job.stage) / RUNTIME_FORMAT_SOURCE, Path(job.stage) / IR_NAMES["fp32"], job.metadata)
    except Exception as exc:  # noqa: BLE001
        if storage_error(exc) is not None:   # a full or failing disk stops the export
            raise
        names = {"fp32": IR_NAMES["fp32"], "bf16": IR_NAMES["fp32"], "int8-static": IR_NAMES["int8-static"]}
        return None, [_failed(_base(names[p], p, ov.weights, ov.n_eval, ov.tolerance_pts), exc) for p in precisions]
    job.memo[_MEMO] = model
    return model, []


def _phase(job, precisions, **int8) -> list[dict]:
    job.say(f"  {job.arch}: OpenVINO IR ({', '.join(precisions)})")
    ok, reason = openvino_available()
    if not ok:
        names = {"fp32": IR_NAMES["fp32"], "bf16": IR_NAMES["fp32"], "int8-static": IR_NAMES["int8-static"]}
        return [skip_record(names[p], p, reason) for p in precisions]
    ov = _job_of(job)
    model, failed = _converted(job, ov, precisions)
    records = failed or _variants(ov, model, precisions, **int8)
    for r in records if not int8 else ():    # the int8 records are announced by the export's int8 loop
        job.say(f"  {job.arch}: {r['path']} openvino {r['precision']} {r.get('status')}"
                + (f" ({r.get('reason')})" if r.get("reason") else ""))
    return records


def fp32(job) -> list[dict]:
    """The float IR of the export, converted from its validated ONNX: ``fp32`` (parity with eager,
    on the job's parity subset) and ``bf16`` (the same file compiled with the bf16 hint, judged by
    retention), both through the compiled model that deploys."""
    return _phase(job, ("fp32", "bf16"))


def int8(job) -> list[dict]:
    """NNCF int8-static of the converted IR along the one ladder (:mod:`.int8`), its accuracy
    control on the job's control split (the calibration samples where there is none)."""
    if "static" not in job.modes:
        return []
    control = job.control
    return _phase(job, ("int8-static",), calib_x=job.calib_x,
                  control_x=job.calib_x if control is None else control[0],
                  control_y=job.calib_y if control is None else control[1])


def export_fp32(job, path: Path) -> dict:
    """The fp32 IR alone (what the contract suite exports): converted from the ONNX beside it."""
    ok, reason = openvino_available()
    if not ok:
        return skip_record(Path(path).name, "fp32", reason)
    export_ir(Path(path).with_name(RUNTIME_FORMAT_SOURCE), Path(path), job.metadata)
    return {"companions": _companions(Path(path))}


def read_metadata(path) -> str:
    """The embedded metadata (rt_info, read without OpenVINO), as the JSON text it was written as."""
    import json

    from .ir import read_ir_metadata
    return json.dumps(read_ir_metadata(path), sort_keys=True)


def file_session(path, threads: int | None = None):
    """The IR compiled as it deploys (fp32 hint), behind a Session."""
    from ..base import Session
    c = compile_ir(Path(path), threads=threads, precision="fp32")
    return Session(c, {"threads_in_force": c.threads_in_force, "execution_precision": c.execution_precision,
                       "openvino": c.record()})
