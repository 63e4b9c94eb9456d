"""What ONNX Runtime really runs: the op census of a model AFTER ONNX Runtime's own graph optimisation.

A QDQ model says what *may* run in int8; ONNX Runtime decides what does. Its optimiser fuses
``DequantizeLinear -> Conv -> QuantizeLinear`` into ``QLinearConv`` only where its selectors
accept the pattern (on x86 with int8 activations, only where a ``QuantizeLinear`` has a single
consumer), and leaves the rest as float ``Conv`` between Q/DQ pairs. The only way to know is to
let a session optimise the graph, save it (``SessionOptions.optimized_model_filepath``) and
count.

Two levels are read:

- ``ORT_ENABLE_ALL`` (what a default session runs): the op counts. This level adds the layout
  transformers: ``NhwcTransformer`` turns ``QLinearConv`` & co. into NHWC kernels and inserts a
  ``Transpose`` wherever an NHWC int8 op meets an NCHW op; ``NchwcTransformer`` rewrites float
  ``Conv`` into ``com.microsoft.nchwc`` ``Conv`` with ``ReorderInput``/``ReorderOutput``. The
  Transpose count is therefore a measure of how often int8 islands meet float ones.
- ``ORT_ENABLE_EXTENDED``: the names of the float convolutions. This level already makes every
  QDQ fusion decision (the set of float convolutions is the same as at ALL) but keeps node names,
  which the NCHWc rewrite loses (``relu_18_nchwc``).
"""
from __future__ import annotations

import tempfile
from collections import Counter
from pathlib import Path

import onnx
import onnxruntime as ort

from ..onnx_graph import in_scopes
from . import session  # looked up at each call: the one session factory

#: float convolutions in an optimised graph, in any domain (ai.onnx, com.microsoft, com.microsoft.nchwc)
FLOAT_CONV_OPS = ("Conv", "FusedConv")
FLOAT_GEMM_OPS = ("Gemm", "FusedGemm", "MatMul", "FusedMatMul")
_WEIGHT_SUFFIXES = ("_DequantizeLinear_Output", "_quantized", "_dequantized")


def optimized_graph(path: Path | str, level: str = "all") -> onnx.ModelProto:
    """The graph a CPU session with the deploy options builds from ``path`` at ``level``
    ('all', what deploys | 'extended')."""
    with tempfile.TemporaryDirectory(prefix="ort-opt-") as d:
        out = Path(d) / "optimized.onnx"
        session.file_session(path, 1, optimized_to=out, level=level, quiet=True)
        return onnx.load(str(out), load_external_data=False)   # op types and names only


def conv_module(node: onnx.NodeProto) -> str:
    """Module path of a (Fused)Conv from its weight initializer name ('' when renamed)."""
    if len(node.input) < 2:
        return ""
    w = node.input[1]
    for s in _WEIGHT_SUFFIXES:
        w = w.replace(s, "")
    return w[: -len(".weight")] if w.endswith(".weight") else ""


def op_counts(model: onnx.ModelProto) -> dict[str, int]:
    return dict(sorted(Counter(n.op_type for n in model.graph.node).items()))


def _summary(counts: dict[str, int]) -> dict[str, int]:
    c = Counter(counts)
    return {"QLinearConv": c["QLinearConv"], "ConvInteger": c["ConvInteger"],
            "float_conv": sum(c[o] for o in FLOAT_CONV_OPS),
            "QLinearAdd": c["QLinearAdd"], "float_add": c["Add"],
            "QGemm": c["QGemm"] + c["QLinearMatMul"] + c["MatMulInteger"],
            "float_gemm": sum(c[o] for o in FLOAT_GEMM_OPS),
            "Transpose": c["Transpose"], "QuantizeLinear": c["QuantizeLinear"],
            "DequantizeLinear": c["DequantizeLinear"]}


def ort_optimized_census(path: Path | str, *, expected_float_nodes=(), expected_float_scopes=()) -> dict:
    """Op census of ``path`` as ONNX Runtime optimises it on this host.

    A float convolution is *expected* when its node name is in ``expected_float_nodes`` (the
    ``nodes_to_exclude`` given to the quantiser) or its module path lies in
    ``expected_float_scopes``; every other one is counted in ``float_conv_unexpected``.
    """
    expected_names = set(expected_float_nodes)
    full = optimized_graph(path, "all")
    counts = op_counts(full)
    ext = optimized_graph(path, "extended")
    ext_counts = op_counts(ext)
    float_convs = [n for n in ext.graph.node if n.op_type in FLOAT_CONV_OPS]
    unexpected = [n.name for n in float_convs
                  if n.name not in expected_names and not in_scopes(conv_module(n), expected_float_scopes)]
    out = {"level": "ORT_ENABLE_ALL", "onnxruntime": ort.__version__, **_summary(counts),
           "float_conv_nodes": [n.name for n in float_convs],
           "float_conv_unexpected": len(unexpected),
           "op_counts": counts,
           "extended": {k: v for k, v in _summary(ext_counts).items()
                        if k in ("QLinearConv", "ConvInteger", "float_conv", "QLinearAdd", "float_add", "Transpose")}}
    if unexpected:
        out["float_conv_unexpected_nodes"] = unexpected
    return out
