"""``pt2e_static_variant``: the PT2E int8-static ``.pt2`` of an export and its manifest record.

Each attempt is built by the backend (:func:`drift_edge.backends.pt2.quantize.build_package`:
quantise, census, compile, lowering checks) in a folder of its own, run from the saved package
on the held-out samples and judged by the one ladder (:mod:`.ladder`) with the stage this runtime
has: the named sensitive scopes kept in float. The kept package (first within the tolerance,
else the smallest drop) becomes the artifact.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch

from ...quantize.settings import check_method
from ..calibration import FLOAT_FRONTEND, labelled_samples, select_calibration
from . import quantize as pt2q
from ..torch_macs import float_module_macs
from ..torchscript.quantize import run_torch
from ...records import tolerance_field
from ...errors import storage_error
from ...fileio import sha256_file
from ...hostinfo import int8_saturates, isa_record
from ...retention import retention
from ...warninglines import caught_warnings, warning_lines
from ...quantize.fallback import Attempt, ladder
from ...quantize.ladder import Built, Staging, record_failure, record_kept, run_ladder
from ...quantize.settings import SENSITIVE_SCOPES, check_weights

__all__ = ["pt2e_static_variant"]


def _base_record(calib, eval_x, calibration, weights, tolerance_pts, reduce_range) -> dict:
    return {"path": pt2q.ARTIFACT_NAME, "runtime": "pt2", "precision": "int8-static", "sha256": None,
            "bytes": None, "status": None, "int8_mac_share": None, "op_census": None, "float_islands": None,
            "excluded": [], "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None,
            "logit_cosine": None, "n_samples": len(eval_x), "calibration": calibration, "n_calib": len(calib),
            "host_isa": isa_record(), "reduce_range": bool(reduce_range), "weights": weights,
            "tolerance": tolerance_field(weights == "trained", tolerance_pts),
            "engine": pt2q.ENGINE, "versions": {"torch": torch.__version__, "torchao": pt2q.torchao_version()}}


def _embedded(metadata: dict, excluded, info: dict, calibration, n_calib, reduce_range, weights) -> dict:
    q = {"precision": "int8-static", "runtime": "pt2", "engine": pt2q.ENGINE, "host_isa": isa_record(),
         "reduce_range": bool(reduce_range), "weights": weights, "excluded": list(excluded),
         "float_frontend": list(FLOAT_FRONTEND), "calibration": calibration, "n_calib": int(n_calib),
         "observer": info.get("observer"), "activation_dtype": "uint8 per-tensor affine",
         "weight_dtype": "int8 per-channel symmetric", "torchao": pt2q.torchao_version()}
    return {**metadata, "precision": "int8-static", "host_isa": isa_record(), "quantization": q}


def _columns(b: Built, first: Built) -> dict:
    """The attempts table's PT2E column (beside the shared ones)."""
    return {"compile_s": b.census.get("compile_s")}


def pt2e_static_variant(model, out_dir, *, calib_x: np.ndarray, eval_x: np.ndarray, eval_y: np.ndarray,
                        metadata: dict, tolerance_pts: float = 1.0, calibration: str = "minmax",
                        weights: str = "trained", n_calib: int | None = None, reduce_range: bool | None = None,
                        freezing: bool = True, dynamic_batch: bool = False, threads: int | None = None) -> dict:
    """Write ``out_dir/model.int8-static.pt2``; return its record (shaped like
    ``quantize_variants``'s). Judged on ``eval_x``/``eval_y`` from the saved package against the
    fp32 PyTorch ``model``; with trained weights a drop of more than ``tolerance_pts`` accuracy
    points is retried with ``SENSITIVE_SCOPES`` in float, then ``failed-tolerance``. No compiler
    or no torchao: ``status: "skipped"`` with ``reason``. An exception: ``status: "failed"``.
    ``dynamic_batch``/``threads``: the package's batch range and thread count, as in
    :func:`drift_edge.backends.pt2.export.export_pt2` (default: batch 1, the caller's thread count)."""
    calibration = check_method(calibration)
    check_weights(weights)
    eval_x, eval_y = labelled_samples(eval_x, eval_y)
    calib = select_calibration(calib_x, n_calib)
    reduce_range = int8_saturates() if reduce_range is None else bool(reduce_range)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / pt2q.ARTIFACT_NAME
    rec = _base_record(calib, eval_x, calibration, weights, tolerance_pts, reduce_range)
    ok, why = pt2q.pt2e_available()
    if not ok:
        rec.update(status="skipped", reason=why, n_calib=0)
        return rec
    fp32 = copy.deepcopy(model).eval()
    ref = run_torch(fp32, eval_x)
    num_classes = int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1]))
    float_macs = float_module_macs(fp32, eval_x[:1])
    present = {n for n, _ in fp32.named_modules()}
    sensitive = tuple(s for s in SENSITIVE_SCOPES if s in present)
    judged = weights == "trained"
    t0 = time.perf_counter()
    with caught_warnings() as caught, Staging.under(out_dir, ".pt2e-") as staging:
        try:
            def build(att: Attempt) -> Built:
                dst = staging.attempt_path(pt2q.ARTIFACT_NAME)
                loaded, out = pt2q.build_package(
                    fp32, dst, list(att.excluded), calib=calib, float_macs=float_macs,
                    metadata_of=lambda info: _embedded(metadata, att.excluded, info, calibration, len(calib),
                                                       reduce_range, weights),
                    calibration=calibration, reduce_range=reduce_range, freezing=freezing,
                    dynamic_batch=dynamic_batch, threads=threads)
                logits, ran = pt2q.run_package(loaded, eval_x)
                return Built(excluded=list(att.excluded), census=out, attempt=att, path=dst, extra=ran,
                             retention=retention(ref, logits, eval_y, num_classes, tolerance_pts=tolerance_pts))

            # the stage this runtime has (drift_edge.quantize.fallback): the named sensitive scopes in float
            named = ladder("pt2", saturates=reduce_range, ranked=lambda best: [], named_scopes=sensitive)[-1]
            chosen, builds, fallback = run_ladder(Attempt(), build, tolerance_pts=tolerance_pts,
                                                  enabled=judged and bool(sensitive), stages=[named],
                                                  stage_names=["named-scopes"])
            Staging.publish((chosen.path, final))
            record_kept(rec, chosen, builds, fallback, judged=judged, tolerance_pts=tolerance_pts, columns=_columns)
            rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            first_line = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ""
            record_failure(rec, exc, final, f"{type(exc).__name__}: {first_line}")
    rec["total_s"] = round(time.perf_counter() - t0, 3)
    lines = warning_lines(caught)
    if any(pt2q.CAT_WARNING in str(w.message) for w in caught):
        rec["cat_warning"] = True
    if lines:
        rec["warnings"] = lines
    return rec
