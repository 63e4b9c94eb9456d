"""Benchmarks: every (artifact, thread count) timed in a fresh subprocess, in interleaved rounds.

Kept import-light on purpose: ``python -m drift_edge.bench.worker`` for ONNX Runtime must not
pay for importing torch. Import ``run_bench`` from ``drift_edge.bench.runner``, or lazily here.
"""
from __future__ import annotations

SCHEMA_VERSION = 1


def run_bench(*args, **kwargs):
    """See :func:`drift_edge.bench.runner.run_bench`."""
    from .runner import run_bench as _run
    return _run(*args, **kwargs)


__all__ = ["SCHEMA_VERSION", "run_bench"]
