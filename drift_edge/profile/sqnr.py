"""Per-layer quantisation error of an int8 artifact: the SQNR (dB) of each layer's output
activation in the int8 graph against the same activation of the fp32 graph, on calibration
samples (the training side), as ONNX Runtime's ``qdq_loss_debug`` and NNCF measure it.

The activations come from the backend (``backends/onnxruntime/profile.py`` ``activations``): every
float tensor of both graphs, the int8 graph's dequantised ones matched to the fp32 ones by
``qdq_loss_debug``. The error is of the simulated (QDQ) activations, which the integer kernels
compute up to their requantisation rounding.

OpenVINO and ExecuTorch have no such measurement here (:data:`NOT_MEASURED` says why). OpenVINO's
CPU plugin compiles an int8 IR through low-precision transformations, and an intermediate output
added to the compiled model comes back in the integer domain (measured on edge DRIFT: ReLU outputs
of mean 7e-8 or 0 where fp32 has 0.025-0.032, FakeQuantize outputs all 0), so it cannot be compared
with fp32. ExecuTorch's debug buffer holds the outputs of each delegate call, and XNNPACK runs a
whole subgraph (one stream and more) as one call, so no layer's output is there to compare.
A layer's SQNR is that of the last tensor the layer writes (its output, in graph order), so the
error it shows is accumulated up to that layer.
"""
from __future__ import annotations

import numpy as np

from .layers import LayerMap, layer_of

OPENVINO_REASON = ("not measured: OpenVINO's CPU plugin runs an int8 IR through its low-precision transformations, "
                   "and intermediate outputs come back in the integer domain, not comparable with fp32")
EXECUTORCH_REASON = ("not measured: ExecuTorch's debug buffer holds only each delegate call's outputs, and XNNPACK "
                     "runs whole subgraphs (streams, not layers) as one call")
#: runtimes profiled without a per-layer SQNR, and why
NOT_MEASURED = {"openvino": OPENVINO_REASON, "executorch": EXECUTORCH_REASON}


def sqnr_db(ref: list[np.ndarray], test: list[np.ndarray]) -> float | None:
    """10 log10(signal / noise) over all samples; None where the shapes differ or there is no
    signal; +inf is returned as None (identical tensors say nothing about a layer's error)."""
    a = np.concatenate([np.ravel(r) for r in ref]).astype(np.float64)
    b = np.concatenate([np.ravel(t) for t in test]).astype(np.float64)
    if a.shape != b.shape or not a.size:
        return None
    noise, signal = float(np.sum((a - b) ** 2)), float(np.sum(a ** 2))
    if signal == 0 or noise == 0:
        return None
    return 10.0 * np.log10(signal / noise)


def _per_layer(errors: dict[str, float], order: list[str], path_of) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for t in order:               # the last tensor of each layer wins: its output
        e = errors.get(t)
        path = path_of(t)
        if e is None or not path or not np.isfinite(e):
            continue
        out[layer_of(path)] = {"sqnr_db": float(e), "tensor": t}
    return out


def ort_layer_sqnr(fp32_bytes: bytes, int8_bytes: bytes, x: np.ndarray, layers: LayerMap, order: list[str]) -> dict:
    """ONNX Runtime: ``order`` the fp32 graph's tensors in graph order."""
    from onnxruntime.quantization.qdq_loss_debug import create_activation_matching

    from ..backends.onnxruntime.profile import activations
    match = create_activation_matching(activations(int8_bytes, x), activations(fp32_bytes, x))
    errors = {t: sqnr_db(m["float"], m["post_qdq"]) for t, m in match.items() if "float" in m and "post_qdq" in m}
    return {"layers": _per_layer(errors, order, layers.tensors.get), "n_matched": len(errors),
            "n_samples": int(len(x))}

