"""From a runtime's executed nodes to layers and layer groups, and from an fp32 and an int8
profile of the same model, runtime and thread count to the table that says where int8 time goes.

Each executed node gets a *kind* (compute, reorder, quantise/dequantise, other), the precision it
ran in (``int8`` where its activations are 8-bit integers, else its float type) and its kernel
(ONNX Runtime's op type and domain; OpenVINO's ``primitiveType``).
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from .layers import UNMAPPED, LayerMap, group_key, group_of, layer_of, order_paths, torch_is_compute

COMPUTE = {"Conv", "FusedConv", "QLinearConv", "ConvInteger", "Gemm", "QGemm", "MatMul", "MatMulInteger",
           "QLinearMatMul", "FusedGemm", "FusedMatMul", "Convolution", "GroupConvolution", "FullyConnected",
           "FullyConnectedQuantizedLegacy", "Deconvolution"}
REORDER = {"ReorderInput", "ReorderOutput", "Transpose", "Reorder"}
QDQ = {"QuantizeLinear", "DequantizeLinear", "FakeQuantize", "DynamicQuantizeLinear"}
_INT = {"u8", "i8", "uint8", "int8"}
_FLOAT = {"f32": "fp32", "fp32": "fp32", "float32": "fp32", "bf16": "bf16", "f16": "fp16"}


def kind_of(op_type: str | None) -> str:
    op = op_type or ""
    if "::" in op:                       # a torch op (TorchScript)
        short = op.split("::")[-1]
        if torch_is_compute(op):
            return "compute"
        if short in ("quantize_per_tensor", "quantize_per_channel", "dequantize"):
            return "qdq"
        return "reorder" if short in ("contiguous", "permute", "to") else "other"
    if op in COMPUTE:
        return "compute"
    if op in REORDER:
        return "reorder"
    if op in QDQ:
        return "qdq"
    return "other"


def _precision(node: dict) -> str:
    """ONNX Runtime: the element type of the node's first input; OpenVINO: its runtime precision."""
    t = node.get("precision") or (node.get("in_types") or [None])[0] or ""
    t = str(t).lower()
    if t in _INT:
        return "int8"
    return _FLOAT.get(t, t or "?")


def _kernel(node: dict) -> str:
    if node.get("kernel"):
        return str(node["kernel"])
    dom = node.get("domain")
    return f"{node.get('op_type')}" + (f" [{dom}]" if dom and dom != "ai.onnx" else "")


def _macs(node: dict, path: str, layers: LayerMap) -> int | None:
    if "order" in node:                  # by the eager module the op is
        return dict(layers.order).get(path)
    return layers.macs_of(node["name"], node.get("fused", ()))


def node_rows(result: dict, layers: LayerMap) -> list[dict]:
    """The worker's nodes with ``path``, ``layer``, ``group``, ``kind``, ``exec_precision``,
    ``kernel_name`` and ``macs``. A node no name or tensor resolves takes its neighbours' layer
    (OpenVINO's producers/consumers); what is left is :data:`UNMAPPED`."""
    nodes = result["nodes"]
    paths = {}
    ordered = sorted((n for n in nodes if "order" in n), key=lambda n: n["order"])
    if sum(torch_is_compute(n["op_type"]) for n in ordered) != len(layers.order):
        ordered = []                     # not the eager model's compute calls one for one: map nothing by order
    if ordered:                          # ops in execution order (TorchScript, ExecuTorch): by the eager call order
        for n, p in zip(ordered, order_paths([n["op_type"] for n in ordered], [c for c, _ in layers.order])):
            paths[n["name"]] = p
    for n in nodes:
        if n["name"] not in paths:
            paths[n["name"]] = layers.resolve(n["name"], n.get("fused", ()),
                                              [*n.get("inputs", ()), *n.get("outputs", ())])
    for _ in range(3):   # reorders and quantise nodes: the layer they feed, else the one feeding them
        for n in nodes:
            if not paths[n["name"]]:
                near = [paths.get(c) for c in n.get("consumers", ())] + [paths.get(p) for p in n.get("producers", ())]
                paths[n["name"]] = next((p for p in near if p), "")
    rows = []
    for n in nodes:
        path = paths[n["name"]]
        layer = layer_of(path) if path else UNMAPPED
        kind = kind_of(n.get("op_type"))
        rows.append({"name": n["name"], "op_type": n.get("op_type"), "path": path, "layer": layer,
                     "group": group_of(layer), "kind": kind, "exec_precision": _precision(n),
                     "kernel_name": _kernel(n), "ms": n["ms"], "fused": list(n.get("fused") or ()),
                     "macs": _macs(n, path, layers) if kind == "compute" else None})
    return rows


def summarise(rows: list[dict], key: str) -> dict[str, dict]:
    """Per ``key`` (``layer`` or ``group``): ms, compute ms, reorder ms, quantise/dequantise ms,
    MACs, the precisions and kernels its compute nodes ran, its float compute nodes."""
    out: dict[str, dict] = {}
    for r in rows:
        s = out.setdefault(r[key], {"ms": 0.0, "compute_ms": 0.0, "reorder_ms": 0.0, "qdq_ms": 0.0, "macs": 0,
                                    "precisions": defaultdict(int), "kernels": defaultdict(int), "float_compute": [],
                                    "fused": 0, "nodes": 0})
        s["ms"] += r["ms"]
        s["nodes"] += 1
        s["fused"] += max(0, len(r["fused"]) - 1)
        if r["kind"] == "compute":
            s["compute_ms"] += r["ms"]
            s["macs"] += int(r["macs"] or 0)
            s["precisions"][r["exec_precision"]] += 1
            s["kernels"][r["kernel_name"]] += 1
            if r["exec_precision"] != "int8":
                s["float_compute"].append(r["path"] or r["name"])
        elif r["kind"] == "reorder":
            s["reorder_ms"] += r["ms"]
        elif r["kind"] == "qdq":
            s["qdq_ms"] += r["ms"]
    for s in out.values():
        s["precisions"], s["kernels"] = dict(s["precisions"]), dict(s["kernels"])
    return dict(sorted(out.items(), key=lambda kv: group_key(kv[0])))


def profile_record(result: dict, layers: LayerMap) -> dict:
    """One variant's profile: its rows, layers and groups, and how its per-node sum and its
    profiled runs compare with the bench p50 measured in the same process."""
    rows = node_rows(result, layers)
    node_sum = float(np.median(result["node_sum_ms"])) if result["node_sum_ms"] else None
    run_p50 = float(np.median(result["run_ms"])) if result["run_ms"] else None
    bench = result.get("bench_p50_ms")
    mapped = sum(r["ms"] for r in rows if r["layer"] != UNMAPPED)
    total = sum(r["ms"] for r in rows)
    return {
        "arch": result["arch"], "runtime": result["runtime"], "precision": result["precision"],
        "threads": result["threads"], "tool": result["tool"], "runs": result["runs"], "warmup": result["warmup"],
        "sha256": result.get("sha256"), "artifact": result.get("artifact"),
        "execution_precision": result.get("execution_precision"),
        "bench_p50_ms": bench, "profiled_run_p50_ms": run_p50, "node_sum_p50_ms": node_sum,
        "node_sum_vs_bench": None if not (bench and node_sum) else node_sum / bench,
        "profiler_overhead": None if not (bench and run_p50) else run_p50 / bench - 1.0,
        "mapped_share": mapped / total if total else None,
        "rows": rows, "layers": summarise(rows, "layer"), "groups": summarise(rows, "group"),
    }
