"""Machine peaks per precision: ``python -m drift_edge.bench.gemm --spec JSON`` in a subprocess with
the same thread setup as a model worker.

A record's ``peak_fraction`` divides its achieved FLOP/s by the peak *of its own precision*, so
the peak must be what the host's best kernels reach, not one library's matmul: each precision is
the best of several kernels at several sizes (best-of-N per kernel):

- ``fp32``: ``torch.matmul``, ONNX Runtime ``MatMul`` and an OpenVINO 1x1 convolution (oneDNN);
- ``int8``: an OpenVINO 1x1 convolution with u8 activations and i8 weights (oneDNN's int8
  convolution: vpmaddubsw on AVX2, VNNI, AMX), ONNX Runtime ``MatMulInteger`` u8 x s8 and
  ``torch._int_mm``;
- ``bf16``: ``torch.matmul`` on bfloat16 and OpenVINO with the bf16 hint, only where the host has
  AVX512-BF16 or AMX-bf16.

Measured on an AVX2-only AMD EPYC (1 thread, n = 1024): OpenVINO's int8 convolution 140-153
GFLOP/s against 85-102 for ``MatMulInteger`` and OpenVINO's int8 FullyConnected; ``torch._int_mm``
took 2 s for its first call (no fast int8 GEMM there). The int8 "peak" of one library's matmul
put an OpenVINO int8 record at 100.5 % of it.

**Bounded.** One calibration spends at most ``budget_s`` (default 10 s) per thread count. Every
kernel's first call is timed on its own: one slower than ``max_first_s`` (0.5 s) is dropped, not
timed again (recorded in ``errors``); every kernel is first tried at n = 256, and one whose call
there, scaled to n, would exceed that is dropped at once. The larger size runs only while time
is left.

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
BUDGET_S = 10.0          # per calibration (one thread count), every precision, kernel and size together
MAX_FIRST_S = 0.5        # a kernel whose first call takes longer is dropped, not timed again
PROBE_N = 256            # every kernel's first call is tried at this size first (1/64 of n = 1024)


class SlowKernel(Exception):
    """A kernel whose first call exceeded ``MAX_FIRST_S``: it is not a fast kernel on this host."""


def peak_precision(precision: str) -> str:
    """The peak a record of ``precision`` is compared with."""
    return "int8" if precision.startswith("int8") else precision


def _time_kernel(fn, repeats: int, deadline: float, max_first_s: float, clock=time.perf_counter) -> float:
    """Best time of ``fn`` (s): its first call is timed on its own and may drop the kernel."""
    t0 = clock()
    fn()
    first = clock() - t0
    if first > max_first_s:
        raise SlowKernel(f"first call took {first:.2f} s (> {max_first_s:g} s): dropped")
    fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
        if clock() > deadline and len(times) >= 3:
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


def _ov_conv1x1(n: int, kind: str, threads: int):
    """An n x n x n GEMM as OpenVINO runs a model's convolutions: a 1x1 convolution of n input
    and n output channels over n pixels (32 x n/32). ``int8``: u8 activations (a FakeQuantize of
    256 levels) and i8 weights (a Convert and a scale), the pattern NNCF's IRs have, which the CPU
    plugin runs as an int8 convolution; ``fp32`` / ``bf16``: float weights under that precision hint."""
    import numpy as np
    import openvino as ov
    from openvino import opset13 as ops
    rng = np.random.default_rng(0)
    shape = [1, n, 32, n // 32]
    a = ops.parameter(shape, ov.Type.f32, name="a")
    if kind == "int8":
        lo, hi = ops.constant(np.float32(0.0)), ops.constant(np.float32(2.55))
        x = ops.fake_quantize(a, lo, hi, lo, hi, 256)
        w8 = ops.constant(rng.integers(-127, 127, (n, n, 1, 1)).astype(np.int8))
        w = ops.multiply(ops.convert(w8, ov.Type.f32), ops.constant(np.float32(0.01)))
    else:
        x, w = a, ops.constant(rng.random((n, n, 1, 1), dtype=np.float32))
    y = ops.convolution(x, w, [1, 1], [0, 0], [0, 0], [1, 1])
    hint = {"int8": "f32", "fp32": "f32", "bf16": "bf16"}[kind]
    compiled = ov.Core().compile_model(ov.Model([y], [a], f"gemm_{kind}"), "CPU", {
        "INFERENCE_NUM_THREADS": threads, "INFERENCE_PRECISION_HINT": hint, "PERFORMANCE_HINT": "LATENCY"})
    req = compiled.create_infer_request()
    inp = rng.random(shape, dtype=np.float32)
    return lambda: req.infer({0: inp})


def _kernels(precision: str, n: int, threads: int):
    """``[(name, make)]``: each ``make()`` returns a callable doing one n x n x n GEMM of
    ``precision`` (built lazily, so a kernel that is dropped or out of time costs nothing)."""
    import torch

    def torch_mm(dtype):
        def make():
            g = torch.Generator().manual_seed(0)
            a, b = torch.rand(n, n, generator=g).to(dtype), torch.rand(n, n, generator=g).to(dtype)
            return lambda: torch.matmul(a, b)
        return make

    def int_mm():
        g = torch.Generator().manual_seed(0)
        a = torch.randint(-128, 127, (n, n), generator=g, dtype=torch.int8)
        b = torch.randint(-128, 127, (n, n), generator=g, dtype=torch.int8)
        return lambda: torch._int_mm(a, b)

    def ov(kind):
        return lambda: _ov_conv1x1(n, kind, threads)

    if precision == "fp32":
        return [("onnxruntime MatMul fp32", lambda: _ort_gemm(n, "fp32", threads)),
                ("openvino conv1x1 fp32", ov("fp32")), ("torch.matmul fp32", torch_mm(torch.float32))]
    if precision == "bf16":
        return [("openvino conv1x1 bf16", ov("bf16")), ("torch.matmul bf16", torch_mm(torch.bfloat16))]
    return [("openvino conv1x1 u8s8", ov("int8")), ("onnxruntime MatMulInteger u8s8",
                                                  lambda: _ort_gemm(n, "int8", threads)),
            ("torch._int_mm int8", int_mm)]


def _host_has_bf16() -> bool:
    from ..hostinfo import isa_flags
    f = isa_flags()
    return bool(f.get("avx512_bf16") or f.get("amx_bf16"))


def calibrate(precisions, sizes, threads: int, repeats: int, budget_s: float = BUDGET_S,
              max_first_s: float = MAX_FIRST_S, kernels=_kernels, clock=time.perf_counter,
              probe_n: int = PROBE_N) -> tuple[dict, dict, float]:
    """``(peaks, errors, seconds)``: per precision the best ``{gflops_per_s, kernel, n, best_ms}``
    over its kernels and sizes, within ``budget_s`` in all; ``errors`` says what was dropped or
    not run, and why. Every kernel is first run twice at ``probe_n``: one whose second call,
    scaled to the size it is timed at, would exceed ``max_first_s`` is dropped there, so a slow
    kernel costs milliseconds, not seconds. The smallest size of every precision runs first, so
    each precision gets a peak before a larger size spends the time; the time left is shared
    evenly among the kernels still to run."""
    start = clock()
    deadline = start + budget_s
    peaks: dict[str, dict] = {}
    errors: dict[str, str] = {}
    jobs = []
    for n in sorted(sizes):
        for prec in precisions:
            try:
                jobs += [(n, prec, name, make) for name, make in kernels(prec, n, threads)]
            except Exception as e:  # noqa: BLE001 - a kernel the host or library lacks
                errors[f"{prec}@{n}"] = f"{type(e).__name__}: {e}"[:200]
    dropped: dict[str, str] = {}
    probed: set[str] = set()
    for i, (n, prec, name, make) in enumerate(jobs):
        key = f"{name}@{n}"
        if name in dropped:
            errors[key] = dropped[name]
            continue
        left = deadline - clock()
        if left <= 0:
            errors[key] = f"not run: the {budget_s:g} s calibration budget was spent"
            continue
        try:
            if name not in probed:
                probed.add(name)
                fn = dict(kernels(prec, probe_n, threads))[name]()
                fn()                         # its one-off start-up cost is not the kernel's speed
                t0 = clock()
                fn()
                call = clock() - t0
                projected = call * (n / probe_n) ** 3
                if projected > max_first_s:
                    dropped[name] = (f"dropped: {call * 1e3:.1f} ms per call at n={probe_n}, ~{projected:.1f} s at "
                                     f"n={n} (> {max_first_s:g} s): not a fast kernel on this host")
                    errors[key] = dropped[name]
                    continue
            reps = repeats if n == min(sizes) else max(3, repeats // 3)     # a larger size: fewer, longer calls
            t = _time_kernel(make(), reps, clock() + left / (len(jobs) - i), max_first_s, clock)
        except SlowKernel as e:
            dropped[name] = str(e)
            errors[key] = dropped[name]
            continue
        except Exception as e:  # noqa: BLE001
            errors[key] = f"{type(e).__name__}: {e}"[:200]
            continue
        rate = 2 * n ** 3 / t / 1e9
        if prec not in peaks or rate > peaks[prec]["gflops_per_s"]:
            peaks[prec] = {"gflops_per_s": rate, "kernel": name, "n": n, "best_ms": t * 1e3}
    return peaks, errors, clock() - start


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
    precs = [p for p in spec.get("precisions", PRECISIONS) if p in PRECISIONS]
    skipped = {}
    if "bf16" in precs and not _host_has_bf16():
        precs.remove("bf16")
        skipped["bf16"] = "no AVX512-BF16 or AMX-bf16 on this host"
    peaks, errors, seconds = calibrate(precs, [int(n) for n in spec.get("sizes", SIZES)], threads,
                              repeats=int(spec.get("repeats", 10)), budget_s=float(spec.get("budget_s", BUDGET_S)),
                              max_first_s=float(spec.get("max_first_s", MAX_FIRST_S)))
    errors.update(skipped)
    if "fp32" not in peaks:
        raise RuntimeError(f"no fp32 GEMM kernel ran: {errors}")
    fp32 = peaks["fp32"]["gflops_per_s"]
    return {"ok": True, "threads_requested": threads, "threads_in_force": torch.get_num_threads(),
            "peaks": peaks, "errors": errors, "gflops_per_s": fp32, "seconds": round(seconds, 2),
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
