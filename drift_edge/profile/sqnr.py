"""Per-layer quantisation error of an ONNX Runtime int8 artifact: SQNR (dB) of each layer's output
activation in the int8 (QDQ) graph against the fp32 graph, on calibration samples.

As ONNX Runtime's ``qdq_loss_debug`` does (its functions augment the graphs and match the
tensors): every float activation of both graphs is made a graph output, both run through the
backend's file session (the options that deploy) on the same samples, and each fp32 tensor is
matched to the int8 graph's dequantised one. The error is of the QDQ graph's activations, which
is what ONNX Runtime's integer kernels compute up to their requantisation rounding. A layer's
SQNR is that of the last tensor the layer writes (its output, in graph order), so the error it
shows is accumulated up to that layer.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from .layers import LayerMap, layer_of

_SAVED = "_ReshapedSavedOutput"


def _activations(model_bytes: bytes, x: np.ndarray, tmp: Path, name: str) -> dict[str, list[np.ndarray]]:
    from onnxruntime.quantization.qdq_loss_debug import modify_model_output_intermediate_tensors

    from ..backends.onnxruntime.session import file_session
    src, aug = tmp / f"{name}.onnx", tmp / f"{name}.aug.onnx"
    src.write_bytes(model_bytes)
    modify_model_output_intermediate_tensors(src, aug)
    sess = file_session(aug, quiet=True)
    inp = sess.get_inputs()[0].name
    outs = [o.name for o in sess.get_outputs() if o.name.endswith(_SAVED)]   # the saved copies only
    acts: dict[str, list[np.ndarray]] = {}
    for i in range(len(x)):
        for o, v in zip(outs, sess.run(outs, {inp: x[i:i + 1]})):
            acts.setdefault(o[: -len(_SAVED)], []).append(np.asarray(v))
    return acts


def layer_sqnr(fp32_bytes: bytes, int8_bytes: bytes, x: np.ndarray, layers: LayerMap, order: list[str]) -> dict:
    """``{layer: {"sqnr_db", "tensor"}}`` for every layer with a matched activation, and the
    number of tensors matched. ``order``: the fp32 graph's tensors in graph order."""
    from onnxruntime.quantization.qdq_loss_debug import compute_activation_error, create_activation_matching
    with tempfile.TemporaryDirectory(prefix="drift-edge-sqnr-") as tmp:
        f = _activations(fp32_bytes, x, Path(tmp), "fp32")
        q = _activations(int8_bytes, x, Path(tmp), "int8")
    err = compute_activation_error(create_activation_matching(q, f))
    out: dict[str, dict] = {}
    for t in order:               # the last tensor of each layer wins: its output
        e = err.get(t, {}).get("xmodel_err")
        path = layers.tensors.get(t)
        if e is None or not path or not np.isfinite(e):
            continue
        out[layer_of(path)] = {"sqnr_db": float(e), "tensor": t}
    return {"layers": out, "n_matched": sum(1 for v in err.values() if "xmodel_err" in v), "n_samples": int(len(x))}
