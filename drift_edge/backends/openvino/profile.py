"""Per-node time of an OpenVINO artifact, from the CPU plugin's own counters (``PERF_COUNT``).

The IR is compiled as it deploys (:func:`.compiled.compile_ir`: the precision hint, latency hint,
one stream, the threads asked for, from the verified bytes) with ``PERF_COUNT`` on. After each run
``get_profiling_info`` gives every executed node's time; the compiled graph
(``get_runtime_model``) says what ran: its layer type, runtime precision, the kernel
(``primitiveType``, e.g. ``jit_avx2_I8``, ``brgconv_avx512_amx_I8``), which IR layers it fused
(``originalLayersNames``) and its neighbours, so reorders and fused nodes map back to the
model's layers (drift_edge.profile.layers). The first ``warmup`` runs are left out.
"""
from __future__ import annotations

import numpy as np

from ...artifacts import Artifact
from ...errors import BadInput
from ...telemetry import disable_telemetry
from .availability import reason_of

TOOL = "OpenVINO CPU plugin counters (PERF_COUNT, get_profiling_info, runtime model)"


def _text(rt_info, key: str) -> str:
    try:
        return rt_info[key].astype(str) if key in rt_info else ""
    except Exception:  # noqa: BLE001 - an OVAny that is not text
        return ""


def _runtime_graph(compiled) -> dict[str, dict]:
    out = {}
    for op in compiled.get_runtime_model().get_ordered_ops():
        ri = op.get_rt_info()
        name = op.get_friendly_name()
        out[name] = {
            "op_type": _text(ri, "layerType"), "precision": _text(ri, "runtimePrecision"),
            "kernel": _text(ri, "primitiveType"),
            "fused": [n for n in _text(ri, "originalLayersNames").split(",") if n],
            "producers": [i.get_source_output().get_node().get_friendly_name() for i in op.inputs()],
            "consumers": [t.get_node().get_friendly_name() for o in op.outputs() for t in o.get_target_inputs()],
        }
    return out


def profile_artifact(art: Artifact, x: np.ndarray, *, threads: int | None, runs: int, warmup: int = 3,
                     spin: bool = True) -> dict:
    """Run ``x`` ``warmup + runs`` times through a profiled compilation of ``art`` (as it deploys);
    per executed node its median time per run (ms), layer type, runtime precision, kernel, the IR
    layers it fused and its neighbours. ``run_ms``: each measured run's wall time around
    ``infer``; ``node_sum_ms``: the node times of each run summed. ``spin`` does not apply."""
    disable_telemetry()
    import time

    from .compiled import compile_ir
    try:
        data = (art.read_verified(), art.read_companion(0)) if art.verified else None
        c = compile_ir(art.path, threads=threads, precision=art.precision, batch=1, verify=not art.verified,
                       data=data, extra={"PERF_COUNT": True})
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - OpenVINO raises its own RuntimeError types
        raise BadInput(f"{art.path}: OpenVINO cannot compile it: {reason_of(e)}") from None
    req = c.compiled_model.create_infer_request()
    x = np.ascontiguousarray(x, dtype=np.float32)
    per_node: dict[str, list[float]] = {}
    run_ms, sums = [], []
    for i in range(warmup + runs):
        t0 = time.perf_counter()
        req.infer({0: x})
        wall = (time.perf_counter() - t0) * 1e3
        if i < warmup:
            continue
        run_ms.append(wall)
        total = 0.0
        for p in req.get_profiling_info():
            if str(p.status).rsplit(".", 1)[-1] != "EXECUTED":
                continue
            ms = p.real_time.total_seconds() * 1e3
            per_node.setdefault(p.node_name, []).append(ms)
            total += ms
        sums.append(total)
    graph = _runtime_graph(c.compiled_model)
    nodes = []
    for name, times in per_node.items():
        g = graph.get(name, {})
        nodes.append({"name": name, "op_type": g.get("op_type"), "precision": g.get("precision"),
                      "kernel": g.get("kernel"), "fused": g.get("fused", []), "producers": g.get("producers", []),
                      "consumers": g.get("consumers", []), "ms": float(np.median(times)),
                      "calls": len(times) / max(1, len(run_ms))})
    nodes.sort(key=lambda r: -r["ms"])
    return {"tool": TOOL, "runs": len(run_ms), "warmup": warmup, "threads": c.threads_in_force,
            "run_ms": run_ms, "node_sum_ms": sums, "nodes": nodes, "hint": c.hint}

