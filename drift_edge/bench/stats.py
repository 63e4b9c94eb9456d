"""Latency statistics (numpy) and the stopping rule.

Percentiles are numpy's default ``"linear"`` method: position ``(n - 1) * q / 100`` in the
sorted samples; the standard deviation is the sample one (``ddof=1``, 0 for a single sample).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..errors import BadInput

NOISY_CV = 0.10  # a record whose coefficient of variation is above this is flagged noisy


def _array(samples: Sequence[float], what: str) -> np.ndarray:
    a = np.asarray(samples, dtype=np.float64)
    if a.size == 0:
        raise BadInput(f"{what} of no samples")
    return a


def percentile(samples: Sequence[float], q: float) -> float:
    if not 0 <= q <= 100:
        raise BadInput(f"percentile q must be in [0, 100], got {q}")
    return float(np.percentile(_array(samples, "percentile"), q))


def median(samples: Sequence[float]) -> float:
    return percentile(samples, 50)


def mean(samples: Sequence[float]) -> float:
    return float(_array(samples, "mean").mean())


def std(samples: Sequence[float]) -> float:
    """Sample standard deviation (n - 1); 0 for a single sample."""
    a = _array(samples, "std")
    return float(a.std(ddof=1)) if a.size > 1 else 0.0


def cv(samples: Sequence[float]) -> float:
    """Coefficient of variation std / mean (0 when the mean is 0)."""
    m = mean(samples)
    return std(samples) / m if m > 0 else 0.0


@dataclass(frozen=True)
class StopRule:
    """Warm up until both ``warmup_runs`` and ``warmup_s`` are reached (or ``max_warmup_s``),
    then measure until both ``min_runs`` and ``min_s`` are reached, capped by ``max_s``
    (the cap never cuts below ``floor_runs`` samples) and by ``max_runs``."""
    warmup_runs: int = 3
    warmup_s: float = 0.2
    max_warmup_s: float = 2.0
    min_runs: int = 20
    min_s: float = 0.3
    max_s: float = 3.0
    max_runs: int = 100000
    floor_runs: int = 3

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                raise BadInput(f"stop rule {k} must be a non-negative number, got {v!r}")
        if self.min_runs < 1 or self.max_runs < 1:
            raise BadInput("stop rule min_runs and max_runs must be >= 1")

    def to_dict(self) -> dict:
        return asdict(self)

    def with_overrides(self, **kw) -> StopRule:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


MEASURE_MODES = {
    # one round, short: tests and smoke runs
    "quick": {"rule": StopRule(warmup_runs=2, warmup_s=0.05, max_warmup_s=1.0, min_runs=10, min_s=0.1,
                               max_s=1.5), "rounds": 1},
    # CI-sized default: two interleaved rounds
    "default": {"rule": StopRule(), "rounds": 2},
    # publication numbers
    "thorough": {"rule": StopRule(warmup_runs=10, warmup_s=1.0, max_warmup_s=5.0, min_runs=100, min_s=2.0,
                                  max_s=20.0), "rounds": 5},
}


PRESETS = MEASURE_MODES  # the old name (profiles.py); model presets live in drift_edge.models.presets


def get_mode(name: str) -> tuple[StopRule, int]:
    try:
        p = MEASURE_MODES[name]
    except KeyError:
        raise BadInput(f"unknown measurement mode {name!r}; valid: {', '.join(MEASURE_MODES)}") from None
    return p["rule"], p["rounds"]


def measure(fn: Callable[[], object], rule: StopRule, clock: Callable[[], float] = time.perf_counter) -> dict:
    """Run ``fn`` under the stopping rule; returns ``{"samples_s": [...], "warmup_runs": k,
    "stopped_by": "min_reached" | "max_s" | "max_runs"}``. ``clock`` is injectable for tests."""
    start = clock()
    w = 0
    while True:
        elapsed = clock() - start
        if (w >= rule.warmup_runs and elapsed >= rule.warmup_s) or (elapsed >= rule.max_warmup_s and w >= 1):
            break
        fn()
        w += 1
    samples: list[float] = []
    m_start = clock()
    stopped = "min_reached"
    while True:
        total = clock() - m_start
        n = len(samples)
        if n >= rule.min_runs and total >= rule.min_s:
            break
        if n >= rule.max_runs:
            stopped = "max_runs"
            break
        if total >= rule.max_s and n >= rule.floor_runs:
            stopped = "max_s"
            break
        t0 = clock()
        fn()
        samples.append(clock() - t0)
    return {"samples_s": samples, "warmup_runs": w, "stopped_by": stopped}
