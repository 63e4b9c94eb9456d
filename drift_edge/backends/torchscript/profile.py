"""Per-op time of a TorchScript artifact, from ``torch.profiler``.

The module is the deploy session's (``open_artifact``: the verified bytes, torch's thread count),
run under ``torch.profiler.profile`` (CPU activity). A frozen, traced module has no module
hierarchy left, so each op is reported in execution order (``name`` ``"<k>:<op>"``): the
top-level ops of each ``forward`` call, with their inclusive CPU time. The profile maps them back
to the model's layers by that order (drift_edge.profile.layers.order_paths): the k-th convolution
or linear op is the k-th ``Conv2d`` / ``Linear`` module the eager model calls. ``quantized::`` ops
ran in int8; the others in float. The first ``warmup`` runs are left out.
"""
from __future__ import annotations

import time

import numpy as np

from ...artifacts import Artifact

TOOL = "torch.profiler (CPU activity; ops in execution order)"


def _precision(op: str) -> str:
    return "int8" if op.startswith("quantized::") else "fp32"


def profile_artifact(art: Artifact, x: np.ndarray, *, threads: int | None, runs: int, warmup: int = 3,
                     spin: bool = True) -> dict:
    """Run ``x`` ``warmup + runs`` times through the deploy session of ``art`` under
    ``torch.profiler``; per op (in execution order) its median inclusive time per run (ms)."""
    import torch
    from torch.profiler import ProfilerActivity, profile

    from .session import open_artifact
    session = open_artifact(art, threads, spin)
    for _ in range(warmup):
        session.run(x)
    run_ms = []
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(runs):
            t0 = time.perf_counter()
            session.run(x)
            run_ms.append((time.perf_counter() - t0) * 1e3)
    calls = sorted((e for e in prof.events() if e.cpu_parent is None and e.name == "forward"),
                   key=lambda e: e.time_range.start)
    per_op: list[list[float]] = []
    names: list[str] = []
    sums = []
    for call in calls:
        kids = sorted(call.cpu_children, key=lambda e: e.time_range.start)
        if not names:
            names = [k.name for k in kids]
            per_op = [[] for _ in kids]
        if [k.name for k in kids] != names:   # a call that ran other ops: not comparable, left out
            continue
        for i, k in enumerate(kids):
            per_op[i].append(k.cpu_time_total / 1e3)
        sums.append(sum(k.cpu_time_total for k in kids) / 1e3)
    nodes = [{"name": f"{i}:{op}", "op_type": op, "order": i, "precision": _precision(op),
              "kernel": op, "ms": float(np.median(t)) if t else 0.0, "calls": 1.0}
             for i, (op, t) in enumerate(zip(names, per_op))]
    return {"tool": TOOL, "runs": len(sums), "warmup": warmup, "threads": torch.get_num_threads(),
            "run_ms": run_ms[-len(sums):] if sums else [], "node_sum_ms": sums, "nodes": nodes}
