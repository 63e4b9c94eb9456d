"""What actually runs in int8: MAC-weighted coverage, op census and float islands.

ONNX: MACs per Conv / ConvInteger / QLinearConv / MatMul / MatMulInteger / QLinearMatMul /
Gemm / QGemm node from shapes at batch 1 (``onnx.shape_inference`` on a copy whose symbolic
batch dimension is pinned to 1). A node counts as int8 when it is an integer or QLinear op,
or (QDQ format) when its activation AND its weight both come from ``DequantizeLinear``.

TorchScript / torch.ao: MACs per ``nn.Conv2d`` / ``nn.Linear`` from forward hooks on the float
model (batch 1), attributed by module name to the quantised model's module types.
"""
from __future__ import annotations

import ast
from collections import Counter

import numpy as np
import onnx
import torch
from onnx import shape_inference
from torch import nn

# op_type -> (index of activation input, index of weight input, is int8 by construction)
_ONNX_COMPUTE = {
    "Conv": (0, 1, False), "MatMul": (0, 1, False), "Gemm": (0, 1, False),
    "ConvInteger": (0, 1, True), "MatMulInteger": (0, 1, True),
    "QLinearConv": (0, 3, True), "QLinearMatMul": (0, 3, True), "QGemm": (0, 3, True),
}


# ----------------------------------------------------------------------------- ONNX helpers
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
    total = int8 = 0
    islands, island_modules, unknown = [], [], []
    for node in inferred.graph.node:
        if node.op_type not in _ONNX_COMPUTE:
            continue
        a_idx, w_idx, is_int = _ONNX_COMPUTE[node.op_type]
        if not is_int:
            src = [producers.get(node.input[i]) for i in (a_idx, w_idx) if len(node.input) > i]
            is_int = len(src) == 2 and all(p is not None and p.op_type == "DequantizeLinear" for p in src)
        macs = _node_macs(node, shapes, producers)
        if macs is None:
            unknown.append(node.name)
            macs = 0
        total += macs
        if is_int:
            int8 += macs
        else:
            islands.append(node.name)
            island_modules.append(module_path(node))
    return {"op_census": census, "int8_mac_share": (int8 / total) if total else 0.0,
            "macs_total": int(total), "macs_int8": int(int8), "float_islands": islands,
            "float_island_modules": island_modules, "unknown_mac_nodes": unknown}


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


# ----------------------------------------------------------------------------- torch helpers
def float_module_macs(model: nn.Module, example) -> dict[str, int]:
    """MACs per Conv2d / Linear module (by name) at batch 1, from forward hooks."""
    example = torch.as_tensor(np.asarray(example, dtype=np.float32))
    macs: dict[str, int] = {}
    hooks = []
    for name, mod in model.named_modules():
        if isinstance(mod, nn.Conv2d):
            def hook(m, inp, out, name=name):
                per = (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]
                macs[name] = macs.get(name, 0) + int(out[0].numel()) * per
        elif isinstance(mod, nn.Linear):
            def hook(m, inp, out, name=name):
                macs[name] = macs.get(name, 0) + int(out[0].numel()) * m.in_features
        else:
            continue
        hooks.append(mod.register_forward_hook(hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(example[:1])
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    return macs


def _short_type(mod) -> str:
    t = type(mod)
    mod_path = t.__module__
    for prefix in ("torch.ao.nn.", "torch.nn."):
        if mod_path.startswith(prefix):
            parts = [p for p in mod_path[len(prefix):].split(".") if p != "modules"]
            parts = [p for p in parts if p not in ("conv", "linear", "conv_relu", "linear_relu", "activation",
                                                   "dropout", "pooling", "container", "batchnorm",
                                                   "fused", "conv_fused", "functional_modules")]
            return ".".join(parts + [t.__name__])
    return t.__name__


def is_int8_module(mod) -> bool:
    m = type(mod).__module__
    return m.startswith("torch.ao.nn.quantized") or m.startswith("torch.ao.nn.intrinsic.quantized")


def torch_census(float_macs: dict[str, int], qmodel: nn.Module) -> dict:
    """Int8 MAC share of a torch.ao-quantised model: each float Conv2d/Linear's MACs count as
    int8 when the module at the same name in ``qmodel`` is a quantised module."""
    modules = dict(qmodel.named_modules())
    census: Counter = Counter()
    counted: list[str] = []
    for n, m in modules.items():
        if not n or type(m) is nn.Module or any(n.startswith(c + ".") for c in counted):
            continue                      # root, FX's plain containers, internals of a quantised module
        if is_int8_module(m) or not any(True for _ in m.children()):
            census[_short_type(m)] += 1
            if is_int8_module(m):
                counted.append(n)
    graph = getattr(qmodel, "graph", None)
    if graph is not None and hasattr(graph, "nodes"):          # FX GraphModule: functions too
        for node in graph.nodes:
            if node.op == "call_function":
                census[f"fn.{getattr(node.target, '__name__', str(node.target))}"] += 1
            elif node.op == "call_method":
                census[f"method.{node.target}"] += 1
    total = sum(float_macs.values())
    int8 = 0
    islands = []
    for name, macs in float_macs.items():
        q = modules.get(name)
        if q is not None and is_int8_module(q):
            int8 += macs
        else:
            islands.append(name)
    return {"op_census": dict(sorted(census.items())), "int8_mac_share": (int8 / total) if total else 0.0,
            "macs_total": int(total), "macs_int8": int(int8), "float_islands": islands,
            "float_island_modules": list(islands), "unknown_mac_nodes": []}
