"""What a torch.ao (FX) int8 model runs in int8: each float Conv2d/Linear's MACs
(:func:`drift_edge.backends.torch_macs.float_module_macs`) count as int8 when the module at the
same name in the quantised model is a quantised module; the op census counts module types and,
for an FX GraphModule, functions and methods."""
from __future__ import annotations

from collections import Counter

from torch import nn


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
