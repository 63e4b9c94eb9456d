"""ONNX graphs as module scopes and MACs, onnx only (no runtime, no torch): the PyTorch module
path a node came from (:func:`module_path`), the nodes inside module scopes, the compute layers
of a graph, and what runs in int8 (:func:`onnx_census`: MAC-weighted coverage, op census and
float islands). Every runtime that starts from the exported ONNX uses them: ONNX Runtime's
quantiser (nodes kept in float), the int8 census and the measured per-layer sensitivity.

MACs per Conv / ConvInteger / QLinearConv / MatMul / MatMulInteger / QLinearMatMul /
Gemm / QGemm node from shapes at batch 1 (``onnx.shape_inference`` on a copy whose symbolic
batch dimension is pinned to 1). A node counts as int8 when it is an integer or QLinear op,
or (QDQ format) when its activation AND its weight both come from ``DequantizeLinear``.
"""
from __future__ import annotations

import ast
from collections import Counter

import numpy as np
import onnx
from onnx import shape_inference

from .base import MacTally

# op_type -> (index of activation input, index of weight input, is int8 by construction)
_ONNX_COMPUTE = {
    "Conv": (0, 1, False), "MatMul": (0, 1, False), "Gemm": (0, 1, False),
    "ConvInteger": (0, 1, True), "MatMulInteger": (0, 1, True),
    "QLinearConv": (0, 3, True), "QLinearMatMul": (0, 3, True), "QGemm": (0, 3, True),
}


def module_path(node: onnx.NodeProto) -> str:
    """The PyTorch module path a node came from ('' when unknown).

    Dynamo exporter: node names are ``node_Conv_425``; the module path is in the
    ``pkg.torch.onnx.name_scopes`` metadata (``['', 'diff', 'abs_1']``) and, for Conv/Gemm
    (where BatchNorm was folded and the scope is the BN's), in the weight initializer name
    (``enc_r.stem.0.weight``). Legacy exporter: node names like ``/enc_r/stem/stem.0/Conv``.
    """
    if node.op_type in _ONNX_COMPUTE:
        w_idx = _ONNX_COMPUTE[node.op_type][1]
        if len(node.input) > w_idx:
            w = node.input[w_idx]
            for suffix in ("_quantized", "_DequantizeLinear_Output", "_dequantized"):
                w = w.replace(suffix, "")
            if w.endswith(".weight"):
                return w[: -len(".weight")]
    for p in node.metadata_props:
        if p.key == "pkg.torch.onnx.name_scopes":
            try:
                scopes = [s for s in ast.literal_eval(p.value) if s]
            except (ValueError, SyntaxError):
                scopes = []
            if len(scopes) >= 2:
                return scopes[-2]
            return ""
    if node.name.startswith("/"):
        comps = [c for c in node.name.split("/") if c][:-1]
        path: list[str] = []
        for c in comps:
            if path and c.startswith(path[-1] + "."):
                path[-1] = c
            else:
                path.append(c)
        return ".".join(path)
    return ""


def in_scopes(path: str, scopes) -> bool:
    return any(path == s or path.startswith(s + ".") for s in scopes)


def nodes_in_scopes(model: onnx.ModelProto, scopes) -> list[str]:
    """Names of the graph nodes whose module path lies inside one of ``scopes``."""
    return [n.name for n in model.graph.node if n.name and in_scopes(module_path(n), scopes)]


def compute_scopes(model: onnx.ModelProto, skip_scopes=()) -> list[str]:
    """Module paths of the float graph's compute layers (Conv, MatMul, Gemm), in graph order,
    outside ``skip_scopes``: the candidates of a per-layer sensitivity ranking."""
    out = []
    for n in model.graph.node:
        if n.op_type in ("Conv", "MatMul", "Gemm"):
            path = module_path(n)
            if path and not in_scopes(path, skip_scopes) and path not in out:
                out.append(path)
    return out


def _pin_batch(model: onnx.ModelProto) -> onnx.ModelProto:
    m = onnx.ModelProto()
    m.CopyFrom(model)
    init_names = {i.name for i in m.graph.initializer}
    for vi in m.graph.input:
        if vi.name in init_names:
            continue
        dims = vi.type.tensor_type.shape.dim
        if len(dims) and not dims[0].HasField("dim_value"):
            dims[0].Clear()
            dims[0].dim_value = 1
    del m.graph.value_info[:]
    for o in m.graph.output:
        dims = o.type.tensor_type.shape.dim
        if len(dims) and not dims[0].HasField("dim_value"):
            dims[0].Clear()
            dims[0].dim_value = 1
    return shape_inference.infer_shapes(m, strict_mode=False)


def _shapes(model: onnx.ModelProto) -> dict[str, list[int | None]]:
    out: dict[str, list[int | None]] = {}
    for vi in list(model.graph.value_info) + list(model.graph.input) + list(model.graph.output):
        t = vi.type.tensor_type
        if t.HasField("shape"):
            out[vi.name] = [d.dim_value if d.HasField("dim_value") else None for d in t.shape.dim]
    for init in model.graph.initializer:
        out[init.name] = list(init.dims)
    return out


def _node_macs(node, shapes, producers) -> int | None:
    a_idx, w_idx, _ = _ONNX_COMPUTE[node.op_type]

    def shape_of(name):
        s = shapes.get(name)
        if s is None and name in producers and producers[name].op_type == "DequantizeLinear":
            s = shapes.get(producers[name].input[0])
        return s

    y = shape_of(node.output[0])
    w = shape_of(node.input[w_idx]) if len(node.input) > w_idx else None
    a = shape_of(node.input[a_idx])
    if y is None or any(d is None for d in y):
        return None
    out_elems = int(np.prod(y)) if y else 1
    op = node.op_type
    if op in ("Conv", "ConvInteger", "QLinearConv"):
        if w is None or any(d is None for d in w):
            return None
        return out_elems * int(np.prod(w[1:]))            # (Cin/groups) * kh * kw per output
    if op in ("Gemm", "QGemm"):
        trans_a = next((at.i for at in node.attribute if at.name == "transA"), 0)
        if a is None or len(a) != 2 or a[1 - trans_a] is None:
            return None
        return out_elems * int(a[1 - trans_a])            # K
    if a is None or a[-1] is None:                        # MatMul family: K = A's last dim
        return None
    return out_elems * int(a[-1])


def onnx_census(model: onnx.ModelProto | str) -> dict:
    """Op census and int8 MAC share of an ONNX graph.

    Returns ``{op_census, int8_mac_share, macs_total, macs_int8, float_islands,
    float_island_modules, unknown_mac_nodes}``.
    """
    if not isinstance(model, onnx.ModelProto):
        model = onnx.load(str(model))
    census = dict(sorted(Counter(n.op_type for n in model.graph.node).items()))
    inferred = _pin_batch(model)
    shapes = _shapes(inferred)
    producers = {o: n for n in inferred.graph.node for o in n.output}
    tally = MacTally()
    for node in inferred.graph.node:
        if node.op_type not in _ONNX_COMPUTE:
            continue
        a_idx, w_idx, is_int = _ONNX_COMPUTE[node.op_type]
        if not is_int:
            src = [producers.get(node.input[i]) for i in (a_idx, w_idx) if len(node.input) > i]
            is_int = len(src) == 2 and all(p is not None and p.op_type == "DequantizeLinear" for p in src)
        tally.add(node.name, "" if is_int else module_path(node), _node_macs(node, shapes, producers), is_int)
    return {"op_census": census, **tally.coverage()}


def compute_nodes(model: onnx.ModelProto) -> dict[str, dict]:
    """Every compute node of an ONNX graph (Conv, MatMul, Gemm and their integer forms) by name:
    its op type, module path and multiply-adds at batch 1 (None where shapes do not say)."""
    inferred = _pin_batch(model)
    shapes = _shapes(inferred)
    producers = {o: n for n in inferred.graph.node for o in n.output}
    return {n.name: {"op_type": n.op_type, "path": module_path(n), "macs": _node_macs(n, shapes, producers)}
            for n in inferred.graph.node if n.op_type in _ONNX_COMPUTE}


def qdq_unwrapped_convs(model: onnx.ModelProto) -> list[str]:
    """Conv/Gemm/MatMul nodes whose activation or weight does NOT come from DequantizeLinear."""
    producers = {o: n for n in model.graph.node for o in n.output}
    bad = []
    for n in model.graph.node:
        if n.op_type in ("Conv", "Gemm", "MatMul"):
            if not all(producers.get(n.input[i]) is not None and producers[n.input[i]].op_type == "DequantizeLinear"
                       for i in (0, 1)):
                bad.append(n.name)
    return bad
