"""Machine peaks per precision: ``python -m drift_edge.bench.gemm --spec JSON`` in a subprocess with
the same thread setup as a model worker.

A record's ``peak_fraction`` divides its achieved FLOP/s by the peak *of its own precision*, so
the peak must be what the host's best kernels reach, not one library's matmul: each precision is
the best of several GEMM kernels at several sizes (best-of-N per kernel):

- ``fp32``: ``torch.matmul`` and ONNX Runtime ``MatMul``;
- ``int8``: ``torch._int_mm`` (oneDNN: VNNI / AMX-int8) and ONNX Runtime ``MatMulInteger`` u8 x s8;
- ``bf16``: ``torch.matmul`` on bfloat16 (AVX512-BF16 / AMX-bf16), only where the host has it.

FLOP convention: one n x n x n GEMM is ``2 n^3`` operations (a multiply and an add per MAC).
fvcore's GFLOPs count MACs, so the bench compares ``2 * gflops`` of a model with these peaks.
``unit_ms`` is the time of a 1024^3 GEMM at the fp32 peak (the ``gemm`` reference of profiles).
"""
from __future__ import annotations

import json
import os
import sys
import time

from .worker import MARK, THREAD_ENV, peak_rss_mb, pin_to

SIZES = (1024, 2048)
UNIT_N = 1024
PRECISIONS = ("fp32", "int8", "bf16")


def peak_precision(precision: str) -> str:
    """The peak a record of ``precision`` is compared with."""
    return "int8" if precision.startswith("int8") else precision


def _best(fn, repeats: int, deadline: float) -> float:
    fn()
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() > deadline and len(times) >= 3:
            break
    return min(times)


def _ort_gemm(n: int, kind: str, threads: int):
    import numpy as np
    import onnxruntime as ort
    from onnx import TensorProto, helper
    rng = np.random.default_rng(0)
    if kind == "fp32":
        a_t, w_t, y_t, op = TensorProto.FLOAT, TensorProto.FLOAT, TensorProto.FLOAT, "MatMul"
        w = rng.random((n, n), dtype=np.float32)
        a = rng.random((n, n), dtype=np.float32)
    else:
        a_t, w_t, y_t, op = TensorProto.UINT8, TensorProto.INT8, TensorProto.INT32, "MatMulInteger"
        w = rng.integers(-128, 127, (n, n)).astype(np.int8)
        a = rng.integers(0, 255, (n, n)).astype(np.uint8)
    g = helper.make_graph([helper.make_node(op, ["a", "w"], ["y"])], "gemm",
                          [helper.make_tensor_value_info("a", a_t, [n, n])],
                          [helper.make_tensor_value_info("y", y_t, [n, n])],
                          [helper.make_tensor("w", w_t, [n, n], w.tobytes(), raw=True)])
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])
    return lambda: sess.run(None, {"a": a})


def _kernels(precision: str, n: int, threads: int):
    """``[(name, callable)]`` doing one n x n x n GEMM of ``precision``."""
    import torch
    g = torch.Generator().manual_seed(0)
    out = []
    if precision == "fp32":
        a, b = torch.rand(n, n, generator=g), torch.rand(n, n, generator=g)
        c = torch.empty(n, n)
        out.append(("torch.matmul fp32", lambda: torch.matmul(a, b, out=c)))
        out.append(("onnxruntime MatMul fp32", _ort_gemm(n, "fp32", threads)))
    elif precision == "bf16":
        a, b = torch.rand(n, n, generator=g).bfloat16(), torch.rand(n, n, generator=g).bfloat16()
        out.append(("torch.matmul bf16", lambda: torch.matmul(a, b)))
    else:
        a = torch.randint(-128, 127, (n, n), generator=g, dtype=torch.int8)
        b = torch.randint(-128, 127, (n, n), generator=g, dtype=torch.int8)
        out.append(("torch._int_mm int8", lambda: torch._int_mm(a, b)))
        out.append(("onnxruntime MatMulInteger u8s8", _ort_gemm(n, "int8", threads)))
    return out


def _host_has_bf16() -> bool:
    from ..hostinfo import isa_flags
    f = isa_flags()
    return bool(f.get("avx512_bf16") or f.get("amx_bf16"))


def run(spec: dict) -> dict:
    from ..telemetry import disable_telemetry
    disable_telemetry()
    threads = int(spec["threads"])
    for k in THREAD_ENV:
        os.environ[k] = str(threads)
    if spec.get("pin"):
        pin_to(threads)
    import torch
    torch.set_num_threads(threads)
    torch.set_num_interop_threads(1)
    repeats = int(spec.get("repeats", 10))
    max_s = float(spec.get("max_s", 5.0))
    sizes = [int(n) for n in spec.get("sizes", SIZES)]
    peaks, errors = {}, {}
    for prec in spec.get("precisions", PRECISIONS):
        if prec == "bf16" and not _host_has_bf16():
            errors[prec] = "no AVX512-BF16 or AMX-bf16 on this host"
            continue
        best = None
        for n in sizes:
            try:
                kernels = _kernels(prec, n, threads)
            except Exception as e:  # noqa: BLE001 - a kernel the host or library lacks
                errors[f"{prec}@{n}"] = f"{type(e).__name__}: {e}"[:200]
                continue
            for name, fn in kernels:
                try:
                    t = _best(fn, repeats, time.perf_counter() + max_s / max(1, len(sizes) * len(kernels)))
                except Exception as e:  # noqa: BLE001
                    errors[f"{name}@{n}"] = f"{type(e).__name__}: {e}"[:200]
                    continue
                rate = 2 * n ** 3 / t / 1e9
                if best is None or rate > best["gflops_per_s"]:
                    best = {"gflops_per_s": rate, "kernel": name, "n": n, "best_ms": t * 1e3}
        if best is not None:
            peaks[prec] = best
    if "fp32" not in peaks:
        raise RuntimeError(f"no fp32 GEMM kernel ran: {errors}")
    fp32 = peaks["fp32"]["gflops_per_s"]
    return {"ok": True, "threads_requested": threads, "threads_in_force": torch.get_num_threads(),
            "peaks": peaks, "errors": errors, "gflops_per_s": fp32,
            "unit_ms": 2 * UNIT_N ** 3 / (fp32 * 1e9) * 1e3, "peak_rss_mb": peak_rss_mb()}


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
