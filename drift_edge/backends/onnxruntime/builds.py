"""The ONNX Runtime and TorchScript int8 build of one attempt, and its measurement: quantise
through the runtime's backend (``drift_edge.backends.onnxruntime.quantize``,
``drift_edge.backends.torchscript.quantize``), save with the embedded metadata, take the census,
and run the saved file through the session that deploys for the predictions that the ladder
(:mod:`.ladder`) judges. Also the measured per-layer sensitivity of the ``sensitive-layers``
stage (on ONNX Runtime, fast to re-quantise; its scopes are module names, so TorchScript uses it
too)."""
from __future__ import annotations

import json
import shutil
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import onnx
import torch

from ...batching import run_batched
from ..calibration import FLOAT_FRONTEND
from ..onnx_graph import compute_scopes, nodes_in_scopes, onnx_census
from . import quantize as ort_quantize
from .activation import ACTIVATION_DTYPES, ACTIVATIONS, choose_activation
from .census import ort_optimized_census
from ..torchscript import quantize as ts_quantize
from ..torchscript.census import torch_census
from ..torchscript.session import file_session as torchscript_file_session
from ...retention import retention
from ...quantize.fallback import RANK_SAMPLES, Attempt, rank_layers
from ...quantize.ladder import Built, Staging
from ...quantize.settings import QuantSettings


@dataclass(frozen=True)
class QuantJob:
    """The fp32 model, its reference predictions and the data, shared by every variant."""
    model: torch.nn.Module
    onnx_fp32: Path
    out_dir: Path
    tmp: Path
    calib: np.ndarray
    eval_x: np.ndarray
    eval_y: np.ndarray
    ref: np.ndarray
    num_classes: int
    float_macs: dict
    metadata: dict
    sensitive: tuple[str, ...]
    host_isa: dict
    staging: Staging


@dataclass
class OnnxWork:
    """Built once, reused by every ONNX variant and fallback attempt."""
    pre: Path | None = None
    activation: str | None = None             # resolved activation type ("uint8" | "int8")
    activation_choice: dict | None = None
    sensitivity: dict | None = None           # the measured per-layer ranking, shared by both runtimes

    def calibration_cache(self, tmp: Path, attempt: Attempt) -> Path:
        return tmp / f"calibration.{attempt.calibration_key}.json"


def rank_sensitivity(best: Attempt, job: QuantJob, settings: QuantSettings, work: OnnxWork) -> dict:
    """Measured per-layer sensitivity on ONNX Runtime (fast to re-quantise), on at most
    ``RANK_SAMPLES`` held-out samples; the scopes are module names, so TorchScript uses it too."""
    _prepare_onnx(job, work)
    pre_graph = onnx.load(str(work.pre), load_external_data=False)
    candidates = compute_scopes(pre_graph, FLOAT_FRONTEND)
    pick = np.unique(np.linspace(0, len(job.eval_x) - 1, min(RANK_SAMPLES, len(job.eval_x))).round().astype(int))
    x, ref = job.eval_x[pick], job.ref[pick]
    base = best if best.activation is not None else replace(best, activation=work.activation or "uint8")

    def logits_of(att: Attempt) -> np.ndarray:
        dst = job.tmp / f"rank.{job.staging.next_number()}.onnx"
        try:
            _quantize_onnx_file(dst, att, job, work)
            return ort_quantize.run_onnx(dst, x, threads=torch.get_num_threads())
        finally:
            dst.unlink(missing_ok=True)

    out = rank_layers(candidates, logits_of, base, ref)
    out["samples"] = int(len(x))
    return out


def _embedded(mode: str, runtime: str, job: QuantJob, settings: QuantSettings, attempt: Attempt,
              extra: dict) -> dict:
    excluded = list(attempt.excluded)
    q = {"precision": f"int8-{mode}", "runtime": runtime, "host_isa": job.host_isa,
         "reduce_range": attempt.reduce_range, "weights": settings.weights, "excluded": excluded,
         "float_frontend": list(FLOAT_FRONTEND) if mode == "static" else [], **extra}
    if mode == "static":
        q.update({"calibration": attempt.calibration, "n_calib": len(job.calib), "settings": attempt.to_dict()})
    return {**job.metadata, "precision": f"int8-{mode}", "host_isa": job.host_isa, "quantization": q}


def build_variant(mode: str, runtime: str, dst: Path, attempt: Attempt, job: QuantJob,
                  settings: QuantSettings, work: OnnxWork | None = None) -> Built:
    """Quantise one variant with ``attempt``'s settings (``attempt.excluded``: module scopes kept
    in float) through its backend, save it to ``dst``, take its census and its predictions on the
    eval data from the saved file."""
    t0 = time.perf_counter()
    if runtime == "torchscript":
        census, extra, logits = _build_torchscript(mode, dst, attempt, job, settings)
    else:
        work = work or OnnxWork()
        census, extra, logits = _build_onnx(mode, dst, attempt, job, settings, work)
        if mode == "static" and attempt.activation is None:
            # the build resolved the activation type (requested or ``auto``): the ladder's stages read it from
            # the build (the other type; uint8 weights where U8S8 saturates), so the build carries it
            attempt = replace(attempt, activation=work.activation)
    return Built(excluded=list(attempt.excluded), census=census,
                 retention=retention(job.ref, logits, job.eval_y, job.num_classes,
                                     tolerance_pts=settings.tolerance_pts), extra=extra, attempt=attempt,
                 path=dst, seconds=time.perf_counter() - t0)


def _build_torchscript(mode, dst, attempt: Attempt, job: QuantJob, settings: QuantSettings):
    if mode == "dynamic":
        qmodel = ts_quantize.torch_dynamic(job.model)
        extra = {}
        meta = {"engine": "torch.ao quantize_dynamic (nn.Linear)", "activation_dtype": "dynamic quint8",
                "weight_dtype": "qint8"}
    else:
        qmodel, observer = ts_quantize.torch_static(job.model, job.calib, calibration=attempt.calibration,
                                                    reduce_range=attempt.reduce_range,
                                                    exclude_modules=attempt.excluded,
                                                    moving_average=attempt.moving_average)
        extra = {"observer": observer, "activation_dtype": "quint8"}
        meta = {"engine": "torch.ao FX x86", "observer": observer, "activation_dtype": "quint8",
                "weight_dtype": "qint8 per-channel"}
    census = torch_census(job.float_macs, qmodel)
    ts_quantize.save_torchscript(qmodel, job.calib, dst, _embedded(mode, "torchscript", job, settings, attempt, meta))
    ts = torchscript_file_session(dst)          # evaluated through the session that deploys
    embedded = json.loads(ts.info["embedded_metadata"] or "{}")
    if embedded.get("precision") != f"int8-{mode}":
        raise RuntimeError(f"{dst.name}: embedded metadata missing after save")
    return census, extra, run_batched(ts.run, job.eval_x)


def _prepare_onnx(job: QuantJob, work: OnnxWork) -> None:
    if work.pre is None:
        work.pre = ort_quantize.preprocess(job.onnx_fp32, job.tmp / "model.pre.onnx")


def _quantize_onnx_file(dst: Path, attempt: Attempt, job: QuantJob, work: OnnxWork) -> list[str]:
    """Static QDQ of the pre-processed graph with ``attempt``'s settings (its activation type
    resolved) into ``dst``; returns the node names kept in float."""
    return ort_quantize.quantize_onnx_static(
        work.pre, dst, job.calib, calibration=attempt.calibration, reduce_range=attempt.reduce_range,
        exclude_scopes=(*FLOAT_FRONTEND, *attempt.excluded), activation_type=ACTIVATIONS[attempt.activation],
        weight_type=ort_quantize.WEIGHT_TYPES[attempt.weight], per_channel=attempt.per_channel,
        percentile=attempt.percentile, moving_average=attempt.moving_average,
        calibration_cache=work.calibration_cache(job.tmp, attempt))


def _resolve_activation(attempt: Attempt, job: QuantJob, settings: QuantSettings, work: OnnxWork,
                        tmp_out: Path) -> Attempt:
    """The first static build fixes the activation type: requested, or ``auto`` (timed, and
    judged on accuracy for trained weights; see drift_edge.backends.onnxruntime.activation). Writes ``tmp_out`` when it built it."""
    if attempt.activation is not None:
        return attempt
    if work.activation is None and settings.ort_activation == "auto":
        def build(act: str, dst: Path) -> list[str]:
            return _quantize_onnx_file(dst, replace(attempt, activation=act), job, work)

        def drop_of(path: Path) -> float:
            logits = ort_quantize.run_onnx(path, job.eval_x, threads=torch.get_num_threads())
            return -100.0 * retention(job.ref, logits, job.eval_y, job.num_classes)["accuracy_delta"]

        work.activation, chosen_path, work.activation_choice = choose_activation(
            build, job.tmp, job.calib, settings.timing, drop_of=drop_of if settings.judged else None,
            tolerance_pts=settings.tolerance_pts)
        shutil.move(str(chosen_path), tmp_out)
        return replace(attempt, activation=work.activation)
    if work.activation is None:
        work.activation = settings.ort_activation
        work.activation_choice = {"chosen": work.activation, "how": "requested"}
    return replace(attempt, activation=work.activation)


def _build_onnx(mode, dst, attempt: Attempt, job: QuantJob, settings: QuantSettings, work: OnnxWork):
    _prepare_onnx(job, work)
    tmp_out = dst.parent / f"{dst.stem}.unlabelled.onnx"
    extra: dict = {}
    if mode == "dynamic":
        ort_quantize.quantize_onnx_dynamic(work.pre, tmp_out, reduce_range=attempt.reduce_range)
        meta = {"engine": "onnxruntime quantize_dynamic", "weight_dtype": "QInt8"}
        expected_nodes, expected_scopes = [], []
    else:
        scopes = (*FLOAT_FRONTEND, *attempt.excluded)
        resolved = _resolve_activation(attempt, job, settings, work, tmp_out)
        if not tmp_out.exists():
            _quantize_onnx_file(tmp_out, resolved, job, work)
        attempt = resolved
        pre_graph = onnx.load(str(work.pre), load_external_data=False)   # node names only
        nodes = nodes_in_scopes(pre_graph, scopes)
        fallback = set(nodes_in_scopes(pre_graph, attempt.excluded)) if attempt.excluded else set()
        act = ACTIVATION_DTYPES[attempt.activation]
        extra = {"excluded_nodes": [n for n in nodes if n in fallback], "activation_dtype": act,
                 "weight_dtype": ort_quantize.WEIGHT_DTYPES[attempt.weight],
                 "activation_choice": work.activation_choice}
        meta = {"engine": f"onnxruntime quantize_static QDQ {'per-channel' if attempt.per_channel else 'per-tensor'}",
                "activation_dtype": act, "weight_dtype": ort_quantize.WEIGHT_DTYPES[attempt.weight],
                "nodes_to_exclude": nodes,
                "activation_choice": {k: work.activation_choice[k] for k in ("chosen", "how", "p50_ms")
                                      if k in work.activation_choice}}
        expected_nodes, expected_scopes = nodes, scopes
    ort_quantize.embed_metadata(tmp_out, dst, _embedded(mode, "onnxruntime", job, settings, attempt, meta))
    tmp_out.unlink(missing_ok=True)
    census = onnx_census(dst)
    if mode == "static" and census["op_census"].get("ConvInteger"):
        raise RuntimeError("static QDQ model contains ConvInteger")
    extra["ort_optimized_census"] = optimized = ort_optimized_census(
        dst, expected_float_nodes=expected_nodes, expected_float_scopes=expected_scopes)
    if mode == "static" and optimized["float_conv_unexpected"]:
        warnings.warn(f"{optimized['float_conv_unexpected']} convolution(s) still run in float after ONNX Runtime "
                      f"optimisation: {', '.join(optimized['float_conv_unexpected_nodes'][:5])}", RuntimeWarning)
    return census, extra, ort_quantize.run_onnx(dst, job.eval_x, threads=torch.get_num_threads())


__all__ = ["OnnxWork", "QuantJob", "build_variant", "rank_sensitivity"]
