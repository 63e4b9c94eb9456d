"""``openvino_variants``: the OpenVINO artifacts of one export and their manifest records.

From the validated fp32 ONNX (the IR written by ``drift_edge.backends.openvino.export``):
``model.xml``/``.bin`` (fp32 weights), recorded twice, as ``fp32`` (compiled with
``INFERENCE_PRECISION_HINT=f32``, held to the same parity tolerance as ONNX) and as ``bf16`` (the
same file compiled with the hint ``bf16`` where the host has it, judged by accuracy retention like
any reduced precision); and ``model.int8-static.xml``/``.bin`` (NNCF post-training int8, along the
one fallback ladder: ``drift_edge.quantize.openvino``). Records have the shape of the export
pipeline's and of ``quantize.variants``' (``path``, ``runtime``, ``precision``, ``sha256``, ``bytes``, ``status``,
``parity``, ``accuracy``, ``f1``, ``accuracy_delta``, ``top1_agreement``, ``logit_cosine``,
``int8_mac_share``) plus ``companions`` (the ``.bin``: path, sha256, bytes), ``openvino``
(versions, hint, the execution precision and properties read back from the compiled model) and,
for int8, ``nncf`` (version, settings, calibration count, ignored ops, FakeQuantize count, time).

Where OpenVINO cannot run, every record is ``status: "skipped"`` with ``reason``; an exception
in one variant gives ``status: "failed"`` with ``error`` and the others go on.
"""
from __future__ import annotations

import traceback
from pathlib import Path

import numpy as np

from ..backends import run_batched
from ..backends.openvino.availability import RUNTIME, openvino_available, reason_of, skip_record, versions
from ..backends.openvino.compiled import PRECISIONS, Unsupported, bf16_supported, compile_ir
from ..backends.openvino.export import export_ir
from ..backends.openvino.ir import IR_NAMES, bin_path
from ..errors import BadInput, storage_error
from ..fileio import sha256_file
from ..quantize.ladder import RANDOM_NOTE, shown_stats, tolerance_status
from ..quantize.openvino import nncf_int8
#: precision of an int8 IR's non-quantised layers (front end, pooling, eltwise glue). Measured on a
#: Sapphire-Rapids-class Xeon (edge DRIFT, batch 1): bf16 is 8-14 % faster than f32 at equal accuracy
#: and logit cosine; hosts without bf16 fall back to f32 (recorded as ``int8_float_precision``).
INT8_FLOAT_PRECISION = "bf16"


def _companions(xml: Path) -> list[dict]:
    b = bin_path(xml)
    return [{"path": b.name, "sha256": sha256_file(b), "bytes": b.stat().st_size}]


def _ov_block(c, ver: dict) -> dict:
    rec = c.record()
    return {"version": ver.get("openvino"), "telemetry_version": ver.get("openvino-telemetry"), **rec}


def _retention(ref_eval, logits_eval, eval_y, num_classes, trained, tolerance_pts: float | None = None) -> dict:
    from ..retention import retention
    if eval_y is None:
        from ..metrics import logit_cosine
        return {"accuracy": None, "f1": None, "accuracy_delta": None,
                "top1_agreement": float((np.asarray(ref_eval).argmax(1) == np.asarray(logits_eval).argmax(1)).mean()),
                "logit_cosine": logit_cosine(ref_eval, logits_eval)}
    r = retention(ref_eval, logits_eval, eval_y, num_classes, tolerance_pts=tolerance_pts)
    r.pop("n_samples", None)
    r["retention"] = shown_stats(r.pop("stats"), trained)
    if not trained:
        r.update(accuracy=None, f1=None, accuracy_delta=None)
    return r


def _base(path: str, precision: str, weights: str, n_samples: int, tolerance_pts: float) -> dict:
    return {"path": path, "runtime": RUNTIME, "precision": precision, "sha256": None, "bytes": None, "status": None,
            "parity": None, "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None,
            "logit_cosine": None, "int8_mac_share": None, "companions": [], "n_samples": int(n_samples),
            "weights": weights,
            "tolerance": ({"max_accuracy_drop_pts": float(tolerance_pts)} if weights == "trained" else "not-applied")}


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
    ctx = dict(out_dir=out_dir, metadata=dict(metadata), val_x=val_x, val_ref=val_ref, tolerance=dict(tolerance),
               val_names=val_names, n_cases=int(n_cases), eval_y=eval_y, num_classes=num_classes, trained=trained,
               weights=weights, tolerance_pts=float(tolerance_pts), threads=threads, ver=ver, n_eval=n_eval,
               fp32_subset=fp32_subset)
    records, fp32_model, fp32_xml = [], None, out_dir / IR_NAMES["fp32"]
    try:
        fp32_model = export_ir(onnx_fp32, fp32_xml, metadata)
    except Exception as exc:  # noqa: BLE001
        if storage_error(exc) is not None:   # a full or failing disk stops the export
            raise
        return [_failed(_base(names[p], p, weights, n_eval, tolerance_pts), exc) for p in precisions]
    for p in precisions:
        rec = _base(names[p], p, weights, n_eval, tolerance_pts)
        try:
            if p == "fp32":
                rec = _fp32(rec, fp32_xml, ctx)
            elif p == "bf16":
                rec = _bf16(rec, fp32_xml, ctx)
            else:
                rec = _int8(rec, fp32_model, calib_x, settings, int8_float_precision, accuracy_aware,
                            control_x, control_y, ctx)
        except Unsupported as exc:
            rec = skip_record(rec["path"], p, exc.reason)
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            rec = _failed(rec, exc)
        records.append(rec)
    if not {"fp32", "bf16"} & set(precisions):  # the float IR was only the int8 input
        for f in (fp32_xml, bin_path(fp32_xml)):
            f.unlink(missing_ok=True)
    return records


def _failed(rec: dict, exc: BaseException) -> dict:
    rec["status"] = "failed"
    rec["error"] = f"{type(exc).__name__}: {reason_of(exc, 500)}"   # the reason, not core.cpp:105 (traceback below)
    rec["traceback"] = traceback.format_exc(limit=6)
    return rec


def _finish(rec: dict, xml: Path, c, ctx: dict, logits_eval) -> dict:
    rec.update(_retention(ctx["val_ref"][ctx["n_cases"]:], logits_eval, ctx["eval_y"], ctx["num_classes"],
                          ctx["trained"], ctx["tolerance_pts"]))
    rec["sha256"], rec["bytes"] = sha256_file(xml), xml.stat().st_size
    rec["companions"] = _companions(xml)
    rec["openvino"] = _ov_block(c, ctx["ver"])
    return rec


def _parity_ctx(ctx: dict) -> dict:
    """``ctx`` restricted to the edge cases and ``ctx["fp32_subset"]`` of the held-out samples."""
    from .validate import with_cases_subset
    pick = ctx.get("fp32_subset")
    if pick is None:
        return ctx
    x, ref, names, y = with_cases_subset(ctx["val_x"], ctx["val_ref"], ctx["val_names"], ctx["n_cases"],
                                         ctx["eval_y"], pick)
    return {**ctx, "val_x": x, "val_ref": ref, "val_names": names, "eval_y": y, "n_eval": int(len(pick))}


def _fp32(rec: dict, xml: Path, ctx: dict) -> dict:
    from .validate import validate_artifact
    ctx = _parity_ctx(ctx)
    if ctx.get("fp32_subset") is not None:
        rec["accuracy_n_samples"] = rec["n_samples"] = ctx["n_eval"]
    c = compile_ir(xml, threads=ctx["threads"], precision="fp32")
    par = validate_artifact(c, ctx["val_x"], ctx["val_ref"], ctx["tolerance"], ctx["val_names"])
    rec["parity"] = {k: par[k] for k in ("max_abs", "max_rel", "top1_agreement", "ties", "batches", "n_samples",
                                         "tolerance", "per_batch")}
    if par["logits"] is None:  # the runtime failed at every batch size
        rec["sha256"], rec["bytes"], rec["companions"] = sha256_file(xml), xml.stat().st_size, _companions(xml)
        rec["openvino"] = _ov_block(c, ctx["ver"])
    else:
        rec = _finish(rec, xml, c, ctx, par["logits"][ctx["n_cases"]:])
    rec["status"] = "ok" if par["ok"] else "failed-validation"
    if par["failures"]:
        rec["failures"] = par["failures"][:20]
    rec["int8_mac_share"] = 0.0
    return rec


def _reduced(rec: dict, xml: Path, c, ctx: dict) -> dict:
    """Shared by bf16 and int8: parity figures for information, accuracy retention decides."""
    from .validate import compare
    out = run_batched(c, ctx["val_x"], 7)
    cmp = compare(ctx["val_ref"], out, ctx["tolerance"])
    rec["parity"] = {"max_abs": cmp["max_abs"], "max_rel": cmp["max_rel"], "top1_agreement": cmp["top1_agreement"],
                     "ties": cmp["ties"], "batches": [7], "n_samples": len(out), "tolerance": "not-applied",
                     "edge_case_top1_agreement": (float((out[:ctx["n_cases"]].argmax(1) ==
                                                         ctx["val_ref"][:ctx["n_cases"]].argmax(1)).mean())
                                                  if ctx["n_cases"] else None)}
    rec = _finish(rec, xml, c, ctx, out[ctx["n_cases"]:])
    if not ctx["trained"]:
        rec["status"], rec["accuracy_note"] = "ok", RANDOM_NOTE
    else:
        rec["status"], failure = tolerance_status(rec["retention"], ctx["tolerance_pts"])
        if failure:
            rec["failure"] = failure
    return rec


def _bf16(rec: dict, xml: Path, ctx: dict) -> dict:
    ok, reason = bf16_supported()
    if not ok:
        raise Unsupported(reason)
    c = compile_ir(xml, threads=ctx["threads"], precision="bf16")
    rec = _reduced(rec, xml, c, ctx)
    rec["int8_mac_share"] = 0.0
    rec["compile_precision"] = "bf16"   # the same IR as fp32; only the compile hint differs
    return rec


def _int8(rec, fp32_model, calib_x, settings, float_precision, accuracy_aware, control_x, control_y, ctx) -> dict:
    """NNCF int8 of the fp32 IR along the one ladder (``drift_edge.quantize.openvino``), each
    attempt measured as a reduced precision (:func:`_reduced`); NNCF's accuracy control runs on
    ``control_x``/``control_y`` (default: the held-out samples)."""
    cx = control_x if control_x is not None else ctx["val_x"][ctx["n_cases"]:]
    cy = control_y if control_y is not None else ctx["eval_y"]
    return nncf_int8(rec, fp32_model, calib_x, settings, float_precision, accuracy_aware, (cx, cy), ctx,
                     evaluate=lambda r, xml, c: _reduced(r, xml, c, ctx))
