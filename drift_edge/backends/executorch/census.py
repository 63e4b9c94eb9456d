"""What XNNPACK took, what stayed on ExecuTorch's portable kernels, and how many multiply-adds
each side has.

The lowered edge program (``to_edge_transform_and_lower``'s, before ``to_executorch``) is read
twice: ``executorch.devtools.backend_debug.get_delegation_info`` counts nodes per operator inside and
outside the delegated subgraphs, and the conv/linear nodes left *outside* them (the only
operators with multiply-adds that could fall back) are costed from their shapes. The total is
the conv/linear multiply-adds of the exported ATen program at batch 1 (shape-based, like
``drift_edge.backends.torch_macs.float_module_macs``: one multiply-add per weight per output
element), so ``delegated_mac_share = 1 - non-delegated / total``.

For int8, :func:`int8_macs` counts the conv/linear nodes of the PT2E-converted program whose input
comes from ``dequantize_per_tensor`` and whose weight from ``dequantize_per_channel`` (or
per-tensor): what XNNPACK fuses into a ``qs8`` convolution / fully-connected. ``int8_mac_share``
is those multiply-adds, less any conv/linear left outside the delegate (a quantised conv on the
portable kernels runs as float between dequantise and quantise), over the total.
"""
from __future__ import annotations

from collections import Counter

_CONV_LINEAR = ("conv2d", "convolution", "linear")
_DQ_ACT = ("quantized_decomposed.dequantize_per_tensor",)
_DQ_WEIGHT = ("quantized_decomposed.dequantize_per_channel", "quantized_decomposed.dequantize_per_tensor")


def _is_compute(node) -> bool:
    if node.op != "call_function":
        return False
    name = str(getattr(node.target, "__name__", node.target))
    base = name.split(".")[0].removeprefix("aten_").removeprefix("aten::")
    return any(base == k or base.startswith(k + "_") or name.startswith(f"aten.{k}.") for k in _CONV_LINEAR)


def _numel(shape) -> int:
    n = 1
    for s in shape:
        n *= int(s)
    return n


def node_macs(node) -> int:
    """Multiply-adds of one conv/linear node from its shapes: output elements x weight elements
    per output channel (0 where a shape is unknown)."""
    out = node.meta.get("val")
    w = node.args[1] if len(node.args) > 1 else None
    wv = w.meta.get("val") if hasattr(w, "meta") else None
    if out is None or wv is None or not hasattr(out, "shape") or not hasattr(wv, "shape") or len(wv.shape) < 2:
        return 0
    return _numel(out.shape) * _numel(wv.shape[1:])


def graph_macs(gm) -> int:
    """Conv/linear multiply-adds of an exported (ATen or edge) graph."""
    return sum(node_macs(n) for n in gm.graph.nodes if _is_compute(n))


def _producer(arg) -> str:
    return str(arg.target) if hasattr(arg, "op") and arg.op == "call_function" else ""


def int8_macs(gm) -> tuple[int, int, list[str]]:
    """``(int8 multiply-adds, total, names of the float conv/linear nodes)`` of a PT2E-converted,
    re-exported program."""
    total = q = 0
    floats = []
    for n in gm.graph.nodes:
        if not _is_compute(n):
            continue
        m = node_macs(n)
        total += m
        if (_producer(n.args[0]).startswith(_DQ_ACT) and len(n.args) > 1
                and _producer(n.args[1]).startswith(_DQ_WEIGHT)):
            q += m
        else:
            floats.append(n.name)
    return q, total, floats


def delegation_census(lowered_gm, total_macs: int) -> dict:
    """The delegation of a lowered edge program: subgraphs and nodes delegated, the operators
    that stayed on the portable kernels (with their counts), the conv/linear multiply-adds outside
    the delegate and the share delegated."""
    from executorch.devtools.backend_debug import get_delegation_info
    info = get_delegation_info(lowered_gm)
    ops = sorted((k, v) for k, v in info.delegation_by_operator.items() if k != "getitem")
    delegated = {k: int(v.delegated) for k, v in ops if v.delegated}
    portable = {k: int(v.non_delegated) for k, v in ops if v.non_delegated}
    left = [n for n in lowered_gm.graph.nodes if _is_compute(n)]
    left_macs = sum(node_macs(n) for n in left)
    calls = Counter(str(n.target) for n in lowered_gm.graph.nodes
                    if n.op == "call_function" and "executorch_call_delegate" in str(n.target))
    return {"delegate": "XnnpackBackend", "delegated_subgraphs": int(info.num_delegated_subgraphs),
            "delegated_nodes": int(info.num_delegated_nodes), "portable_nodes": int(info.num_non_delegated_nodes),
            "delegated_ops": delegated, "portable_ops": portable,
            "delegate_calls": int(sum(calls.values())),
            "macs_total": int(total_macs), "macs_portable": int(left_macs),
            "portable_compute_nodes": [n.name for n in left],
            "delegated_mac_share": (1.0 - left_macs / total_macs) if total_macs else None}
