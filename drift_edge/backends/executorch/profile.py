"""Per-operator time of a ``.pte``, from ExecuTorch's event trace (ETDump).

The program is the deploy session's (:func:`.session.open_artifact`: the verified bytes, the
XNNPACK pool sized to ``threads``), opened with ``enable_etdump``. ExecuTorch then records one
event per XNNPACK operator of each delegated subgraph (``"Convolution (NHWC, QC8) IGEMM #3"``: the
operator, its layout and datatype, and its number in the subgraph), one per kernel left on the
portable kernels (``native_call_index_select.out``) and their wrappers (``DELEGATE_CALL``,
``OPERATOR_CALL``, ``Method::execute``). ``executorch.devtools.Inspector`` reads the trace; the
leaf events (operators and portable kernels, not the wrappers) are the nodes, each with its time
in every run (the first ``warmup`` runs are left out).

No ETRecord is needed: the nodes are reported in execution order (``name`` ``"<k>:<event>"``) with
the ATen operator each XNNPACK operator implements (``op_type`` ``"xnnpack::convolution"``), and the
profile maps them to the model's layers by that order, as for TorchScript
(drift_edge.profile.layers.order_paths): the k-th convolution or fully-connected operator is the
k-th ``Conv2d`` / ``Linear`` the eager model calls. Where the counts differ, nothing is mapped by
order. The datatype in the operator's name is the precision it ran in (``QC8``, ``QS8``, ``X8``:
int8; ``F32``, ``X32``: fp32); an operator whose name carries none (``Add (ND)``) gets none.
"""
from __future__ import annotations

import re
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from ...artifacts import Artifact

TOOL = "ExecuTorch ETDump (enable_etdump) read by executorch.devtools.Inspector; XNNPACK operators in execution order"
#: wrapper events around the leaves (their time is their children's)
WRAPPERS = ("DELEGATE_CALL", "OPERATOR_CALL", "Method::execute", "Method::init", "Program::load_method")
#: XNNPACK operator (the name before its parenthesis) -> the ATen operator it implements
XNN_OPS = {"Convolution": "convolution", "Deconvolution": "convolution", "Fully Connected": "linear",
           "Batch Matrix Multiply": "matmul", "Add": "add", "Subtract": "sub", "Multiply": "mul", "Divide": "div",
           "Clamp": "relu", "Convert": "dequantize", "Transpose": "permute", "Copy": "contiguous",
           "Static Reshape": "view", "Max Pooling": "max_pool2d", "Average Pooling": "avg_pool2d",
           "Global Average Pooling": "adaptive_avg_pool2d", "Mean": "mean", "Abs": "abs", "Maximum": "maximum",
           "Minimum": "minimum", "Concatenate": "cat"}
_INT8 = {"QC8", "QS8", "QU8", "QD8", "S8", "U8", "X8", "QC8W", "QC4W"}
_FP = {"F32": "fp32", "X32": "fp32", "F16": "fp16", "X16": "fp16"}
_NUMBER = re.compile(r"\s+#\d+$")


def op_of(event: str) -> tuple[str, str, str | None]:
    """``(op_type, kernel, precision)`` of an event name: ``"Convolution (NHWC, QC8) IGEMM #3"`` ->
    ``("xnnpack::convolution", "Convolution (NHWC, QC8) IGEMM", "int8")``;
    ``"native_call_index_select.out"`` -> ``("aten::index_select", "portable index_select.out", None)``."""
    kernel = _NUMBER.sub("", event)
    if kernel.startswith("native_call_"):
        op = kernel.removeprefix("native_call_")
        return f"aten::{op.split('.')[0]}", f"portable {op}", None
    base = kernel.split(" (")[0].strip()
    short = XNN_OPS.get(base, base.lower().replace(" ", "_"))
    m = re.search(r"\(([^)]*)\)", kernel)
    tokens = [t.strip() for t in m.group(1).split(",")] if m else []
    precision = next(("int8" if t in _INT8 else _FP[t] for t in tokens if t in _INT8 or t in _FP), None)
    return f"xnnpack::{short}", kernel, precision


def _execute_block(inspector):
    """The event block of the ``forward`` calls (the one with operator events)."""
    blocks = [b for b in inspector.event_blocks if any(e.name not in WRAPPERS for e in b.events)]
    if not blocks:
        raise RuntimeError("the event trace holds no operator events (an ExecuTorch built without its "
                           "event tracer, or an XNNPACK without operator profiling)")
    return max(blocks, key=lambda b: len(b.events))


def read_trace(path, warmup: int) -> tuple[list[dict], list[float]]:
    """The leaf events of an ETDump as nodes (median ms over the runs after ``warmup``), and the
    per-run sum of their times (ms)."""
    from executorch.devtools import Inspector
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # "Output Buffer not found": no debug data was asked for
        block = _execute_block(Inspector(etdump_path=str(path)))
    leaves = [e for e in block.events if e.name not in WRAPPERS and e.perf_data is not None]
    per_run = [list(e.perf_data.raw)[warmup:] for e in leaves]
    n = min((len(r) for r in per_run), default=0)
    nodes = []
    for i, (e, times) in enumerate(zip(leaves, per_run)):
        op_type, kernel, precision = op_of(e.name)
        nodes.append({"name": f"{i}:{e.name}", "op_type": op_type, "order": i, "precision": precision,
                      "kernel": kernel, "delegated": bool(e.is_delegated_op),
                      "ms": float(np.median(times[:n])) if n else 0.0, "calls": 1.0})
    sums = [float(sum(r[k] for r in per_run)) for k in range(n)]
    return nodes, sums


def profile_artifact(art: Artifact, x: np.ndarray, *, threads: int | None, runs: int, warmup: int = 3,
                     spin: bool = True) -> dict:
    """Run ``x`` ``warmup + runs`` times through an event-tracing deploy session of ``art``; per
    leaf event (in execution order) its median time per run (ms)."""
    from .session import open_artifact, pool_threads
    session = open_artifact(art, threads, spin, etdump=True)
    run_ms = []
    for k in range(warmup + runs):
        t0 = time.perf_counter()
        session.run(x)
        if k >= warmup:
            run_ms.append((time.perf_counter() - t0) * 1e3)
    with tempfile.TemporaryDirectory(prefix="drift-edge-etdump-") as tmp:
        trace = Path(tmp) / "trace.etdp"
        session.run.write_etdump(trace)
        nodes, sums = read_trace(trace, warmup)
    return {"tool": TOOL, "runs": len(sums), "warmup": warmup, "threads": pool_threads(),
            "run_ms": run_ms[-len(sums):] if sums else [], "node_sum_ms": sums, "nodes": nodes}
