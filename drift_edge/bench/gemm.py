"""Calibrated fp32 GEMM peak: ``python -m drift_edge.bench.gemm --spec JSON`` in a subprocess with
the same thread setup as a model worker; best-of-N ``torch.matmul`` of two n x n fp32 matrices.

FLOP convention: one n x n x n GEMM is ``2 n^3`` FLOPs (a multiply and an add per MAC). fvcore's
GFLOPs count multiply-adds (MACs), so the bench compares ``2 * gflops`` (FLOPs) of a model with
this peak: ``peak_fraction = 2 * gflops * batch / p50_s / gemm_gflops_per_s``.
"""
from __future__ import annotations

import json
import os
import sys
import time

from .worker import MARK, THREAD_ENV, peak_rss_mb, pin_to


def run(spec: dict) -> dict:
    threads = int(spec["threads"])
    for k in THREAD_ENV:
        os.environ[k] = str(threads)
    if spec.get("pin"):
        pin_to(threads)
    import torch
    torch.set_num_threads(threads)
    torch.set_num_interop_threads(1)
    n = int(spec.get("n", 1024))
    repeats = int(spec.get("repeats", 10))
    g = torch.Generator().manual_seed(0)
    a = torch.rand(n, n, generator=g)
    b = torch.rand(n, n, generator=g)
    c = torch.empty(n, n)
    for _ in range(2):
        torch.matmul(a, b, out=c)
    times = []
    budget_end = time.perf_counter() + float(spec.get("max_s", 5.0))
    for _ in range(repeats):
        t0 = time.perf_counter()
        torch.matmul(a, b, out=c)
        times.append(time.perf_counter() - t0)
        if time.perf_counter() > budget_end and len(times) >= 3:
            break
    best = min(times)
    return {"ok": True, "n": n, "threads_requested": threads, "threads_in_force": torch.get_num_threads(),
            "best_s": best, "unit_ms": best * 1e3, "gflops_per_s": 2 * n ** 3 / best / 1e9,
            "n_runs": len(times), "peak_rss_mb": peak_rss_mb()}


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m drift_edge.bench.gemm")
    p.add_argument("--spec", required=True)
    spec = json.loads(p.parse_args(argv).spec)
    try:
        res, code = run(spec), 0
    except Exception as e:  # noqa: BLE001
        res, code = {"ok": False, "error": f"{type(e).__name__}: {e}"[:500]}, 3
    sys.stdout.write(MARK + " " + json.dumps(res) + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
