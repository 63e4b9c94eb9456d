"""ONNX Runtime static int8: choose the activation type (U8S8 or S8S8) by measuring, not guessing.

Why it matters (docs/export-and-int8.md, "Int8 quantisation"; re-measured here): with int8 activations (S8S8) ONNX
Runtime's x86 optimiser converts activations to uint8 only where a ``QuantizeLinear`` has one
consumer, so every convolution whose input also feeds a shortcut stays float
(``DequantizeLinear -> Conv -> QuantizeLinear``) and residual Adds stay float; with uint8
activations (U8S8) every convolution becomes ``QLinearConv`` and every residual Add
``QLinearAdd``. Which is faster is a property of the host's kernels (x86 VNNI/AMX: U8S8; ARM
kernels often prefer S8S8), so ``"auto"`` quantises once per activation type from one shared
calibration, times the two optimised sessions in one process with interleaved rounds, and keeps
the faster file **among those within the accuracy tolerance** (trained weights: the faster
candidate is evaluated on the held-out samples, the other only when the faster loses more than
the tolerance, which is then not chosen). The measurement is recorded with the artifact.
"""
from __future__ import annotations

import platform
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import QuantType

from ...quantize.settings import TimingPlan
from .census import FLOAT_CONV_OPS
from . import session  # looked up at each call: the one session factory

ACTIVATIONS = {"uint8": QuantType.QUInt8, "int8": QuantType.QInt8}
#: QuantType name as recorded in artifacts (``activation_dtype``)
ACTIVATION_DTYPES = {"uint8": "QUInt8", "int8": "QInt8"}



def host_default() -> str:
    """ONNX Runtime's documented choice when a measurement cannot separate the two: uint8
    activations on x86 (its VNNI/AMX kernels are U8S8), int8 elsewhere (ARM)."""
    return "uint8" if platform.machine().lower() in ("x86_64", "amd64", "i386", "i686") else "int8"



def _session(path: Path, threads: int, optimized_to: Path | None = None) -> ort.InferenceSession:
    """A candidate timed with the options it would deploy with (:func:`.session.file_session`)."""
    return session.file_session(path, max(1, int(threads)), optimized_to=optimized_to, quiet=True)


def time_interleaved(paths: Mapping[str, Path], x: np.ndarray, plan: TimingPlan,
                     *, on_graph: Callable[[str, onnx.ModelProto], None] | None = None) -> dict[str, list[float]]:
    """Per-round median latency (ms) of each model on ``x``, sessions built once and rounds
    interleaved so that a noisy neighbour hits every candidate alike. ``on_graph(name, graph)``
    receives each session's optimised graph (ORT_ENABLE_ALL, what was timed)."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    sessions = {}
    with tempfile.TemporaryDirectory(prefix="ort-auto-") as d:
        for name, path in paths.items():
            opt = Path(d) / f"{name}.opt.onnx"
            sessions[name] = _session(path, plan.threads, opt if on_graph else None)
            if on_graph:
                on_graph(name, onnx.load(str(opt), load_external_data=False))
    feeds = {name: {s.get_inputs()[0].name: x} for name, s in sessions.items()}
    for name, s in sessions.items():
        for _ in range(plan.warmup):
            s.run(None, feeds[name])
    rounds: dict[str, list[float]] = {name: [] for name in sessions}
    for _ in range(plan.rounds):
        for name, s in sessions.items():
            times = []
            for _ in range(plan.runs_per_round):
                t0 = time.perf_counter()
                s.run(None, feeds[name])
                times.append((time.perf_counter() - t0) * 1e3)
            rounds[name].append(statistics.median(times))
    return rounds


def pick_activation(p50_ms: Mapping[str, float], float_convs: Mapping[str, int], *,
                    tie_margin: float, default: str, drops: Mapping[str, float] | None = None,
                    tolerance_pts: float | None = None) -> tuple[str, str]:
    """The candidate to keep and why. With ``drops`` (accuracy drop in points per candidate, on
    trained weights) only candidates within ``tolerance_pts`` compete: a faster type that loses
    more is never chosen; where none is within it, speed decides and the record says so (the
    accuracy fallback follows). Among the candidates: the faster; within ``tie_margin`` of each
    other, fewer float convolutions after ORT optimisation, then ``default``."""
    if drops is not None and tolerance_pts is not None:
        within = [k for k in p50_ms if drops[k] <= tolerance_pts + 1e-9]
        lost = ", ".join(f"{k} drop {drops[k]:.2f} pts" for k in p50_ms if k not in within)
        if within and len(within) < len(p50_ms):
            keep = within[0] if len(within) == 1 else None
            if keep is not None:
                others = ", ".join(f"{k} {p50_ms[k] / p50_ms[keep]:.2f}x" for k in p50_ms if k != keep)
                return keep, (f"within the {tolerance_pts:g} pt tolerance (drop {drops[keep]:.2f} pts); not chosen: "
                              f"{lost} (p50 {others} of {keep})")
            p50_ms = {k: p50_ms[k] for k in within}
            float_convs = {k: float_convs[k] for k in within}
        elif not within:
            chosen, why = pick_activation(p50_ms, float_convs, tie_margin=tie_margin, default=default)
            return chosen, f"no type within the {tolerance_pts:g} pt tolerance ({lost}): {why}; the fallback follows"
        else:
            chosen, why = pick_activation(p50_ms, float_convs, tie_margin=tie_margin, default=default)
            return chosen, f"{why}; every type within the {tolerance_pts:g} pt tolerance (drop {drops[chosen]:.2f} pts)"
    fast = min(p50_ms, key=p50_ms.get)
    slow = max(p50_ms, key=p50_ms.get)
    ratio = p50_ms[fast] / p50_ms[slow] if p50_ms[slow] > 0 else 1.0
    if fast != slow and ratio < 1.0 - tie_margin:
        return fast, f"faster: p50 {ratio:.2f}x of {slow}"
    fewest = min(float_convs.values())
    by_graph = [k for k in p50_ms if float_convs[k] == fewest]
    if len(by_graph) == 1:
        return by_graph[0], (f"p50 within {tie_margin:.0%} (ratio {ratio:.2f}); fewer float Conv after "
                             f"ORT optimisation ({float_convs[by_graph[0]]} vs {max(float_convs.values())})")
    return default, f"p50 within {tie_margin:.0%} (ratio {ratio:.2f}) and same graph quality; host default"


def choose_activation(build: Callable[[str, Path], None], workdir: Path, x: np.ndarray,
                      plan: TimingPlan = TimingPlan(), *, drop_of: Callable[[Path], float] | None = None,
                      tolerance_pts: float | None = None) -> tuple[str, Path, dict]:
    """Quantise with each activation type via ``build(activation, dst)``, time the two
    optimised sessions (interleaved) on ``x`` (batch 1) and return
    ``(chosen, path_of_chosen_model, activation_choice_record)``. ``drop_of(path)`` (trained
    weights) gives a candidate's accuracy drop in points on the held-out samples; a candidate
    beyond ``tolerance_pts`` is then not chosen while another is within it. The candidate speed
    would pick is evaluated first, the others only when it is beyond the tolerance (their drop is
    recorded as ``None``: not evaluated)."""
    t0 = time.perf_counter()
    paths = {}
    for act in ACTIVATIONS:
        paths[act] = Path(workdir) / f"auto.{act}.onnx"
        build(act, paths[act])
    graphs: dict[str, dict[str, int]] = {}

    def keep(name, graph):
        c = Counter(n.op_type for n in graph.graph.node)
        graphs[name] = {"QLinearConv": c["QLinearConv"], "float_conv": sum(c[o] for o in FLOAT_CONV_OPS),
                        "Transpose": c["Transpose"]}

    rounds = time_interleaved(paths, x[:1], plan, on_graph=keep)
    p50 = {k: statistics.median(v) for k, v in rounds.items()}
    convs = {k: g["float_conv"] for k, g in graphs.items()}
    chosen, why = pick_activation(p50, convs, tie_margin=plan.tie_margin, default=host_default())
    drops = None
    if drop_of is not None:
        # the speed choice is evaluated first; the others only when it loses more than the
        # tolerance (each evaluation is a pass over the held-out side: 20-35 s at edge size)
        drops = {chosen: float(drop_of(paths[chosen]))}
        if tolerance_pts is not None and drops[chosen] <= tolerance_pts + 1e-9:
            rest = ", ".join(k for k in paths if k != chosen)
            why = (f"{why}; within the {tolerance_pts:g} pt tolerance (drop {drops[chosen]:.2f} pts), so {rest} "
                   "was not evaluated")
        else:
            drops.update({k: float(drop_of(p)) for k, p in paths.items() if k != chosen})
            chosen, why = pick_activation(p50, convs, tie_margin=plan.tie_margin, default=host_default(),
                                          drops=drops, tolerance_pts=tolerance_pts)
    record = {"chosen": chosen, "how": why,
              "p50_ms": {k: round(v, 3) for k, v in p50.items()},
              "accuracy_drop_pts": None if drops is None else
              {k: (round(drops[k], 3) if k in drops else None) for k in paths},
              "judged_on": "speed alone (random weights)" if drops is None else "speed among those within tolerance",
              "round_p50_ms": {k: [round(t, 3) for t in v] for k, v in rounds.items()},
              "optimized_graph": graphs,
              "method": ("one calibration, quantised once per activation type; both ORT_ENABLE_ALL sessions "
                         "timed in this process, batch 1, interleaved rounds, p50 = median of round medians"),
              "plan": asdict(plan),
              "seconds": round(time.perf_counter() - t0, 2)}
    return chosen, paths[chosen], record
