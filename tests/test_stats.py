import math

import numpy as np
import pytest

from drift_edge.bench.rounds import Round
from drift_edge.bench.schema import BenchRecord
from drift_edge.bench.stats import StopRule, cv, mean, measure, percentile, std
from drift_edge.bench.worker import injected_delay_ms, parse_inject


def test_percentiles_exact_on_known_arrays():
    xs = list(range(1, 11))  # 1..10
    assert percentile(xs, 50) == 5.5
    assert percentile(xs, 0) == 1 and percentile(xs, 100) == 10
    assert percentile(xs, 90) == pytest.approx(9.1)
    assert percentile([3.0], 99) == 3.0
    assert percentile(list(range(101)), 99) == 99.0
    rng = np.random.default_rng(0)
    arr = rng.lognormal(size=37).tolist()
    for q in (1, 10, 50, 90, 99):
        assert percentile(arr, q) == pytest.approx(float(np.percentile(arr, q)), rel=1e-12)
    assert percentile(list(reversed(xs)), 50) == 5.5  # order of samples does not matter
    with pytest.raises(ValueError):
        percentile([], 50)


def test_mean_std_cv():
    xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]
    assert mean(xs) == 5.0
    assert std(xs) == pytest.approx(math.sqrt(32 / 7))
    assert cv(xs) == pytest.approx(math.sqrt(32 / 7) / 5)
    assert std([1.0]) == 0.0 and cv([0.0, 0.0]) == 0.0


def _round(samples_ms, **kw):
    return Round(ok=True, samples_ms=tuple(samples_ms), load_ms=1.0, cold_start_ms=2.0, threads_in_force=1, **kw)


ID = dict(arch="drift", preset="tiny", runtime="onnxruntime", precision="fp32", threads=1)


def test_a_record_derives_its_statistics_from_the_pooled_samples_of_its_rounds():
    rec = BenchRecord.from_rounds([_round([1.0] * 10)], batch=4, **ID)
    assert rec.samples_ms == (1.0,) * 10 and rec.n_runs == 10
    assert rec.p50_ms == pytest.approx(1.0) and rec.min_ms == pytest.approx(1.0)
    assert rec.throughput_ips == pytest.approx(4000.0)
    assert rec.cv == 0.0 and rec.noisy is False
    noisy = BenchRecord.from_rounds([_round([1.0, 2.0] * 3), _round([1.0, 2.0] * 2)], batch=1, **ID)
    assert noisy.samples_ms == (1.0, 2.0) * 5 and noisy.n_runs == 10 and noisy.rounds == 2
    assert noisy.noisy is True and noisy.p50_ms <= noisy.p90_ms <= noisy.p99_ms
    assert noisy.p50_ms == pytest.approx(percentile(noisy.samples_ms, 50))
    assert noisy.std_ms == pytest.approx(std(noisy.samples_ms), abs=1e-6)
    assert noisy.cv == pytest.approx(cv(noisy.samples_ms), abs=1e-6)
    assert len(noisy.round_p50_ms) == 2
    assert BenchRecord.from_rounds([_round([1.0, 2.0] * 5)], batch=1, noisy_cv=0.9, **ID).noisy is False


def test_pooled_samples_never_reach_the_results_file():
    rec = BenchRecord.from_rounds([_round([1.0, 3.0])], batch=1, gflops=0.5, **ID)
    d = rec.to_dict()
    assert "samples_ms" not in d and d["p50_ms"] == rec.p50_ms == 2.0
    assert d["gflops_per_s"] == pytest.approx(2 * 0.5 / 2e-3)
    back = BenchRecord.from_dict({**d, "samples_ms": [9.0]})     # a file's statistics stand as written
    assert back.samples_ms == () and back.p50_ms == 2.0 and back.to_dict() == d


def test_a_record_of_no_kept_round_is_a_failed_bench_saying_why():
    rec = BenchRecord.from_rounds([Round.failed("worker exited -9: Killed", peak_rss_mb=12.0),
                                   _round([1.0]).refused("the artifact changed")], batch=1, **ID)
    assert rec.status == "failed-bench" and rec.error == "the artifact changed" and rec.p50_ms is None
    assert rec.rounds_dropped == 2 and rec.rounds_dropped_why == ["round 1: worker exited -9: Killed",
                                                                  "round 2: the artifact changed"]
    assert rec.peak_rss_mb == 12.0 and rec.samples_ms == ()


class FakeClock:
    """Each call to the measured function advances time by ``step``; reading the clock is free."""

    def __init__(self, step):
        self.t, self.step, self.calls = 0.0, step, 0

    def __call__(self):
        return self.t

    def fn(self):
        self.calls += 1
        self.t += self.step(self.calls) if callable(self.step) else self.step


def test_stopping_rule_min_runs_dominates():
    c = FakeClock(0.001)
    rule = StopRule(warmup_runs=3, warmup_s=0.0, min_runs=20, min_s=0.005, max_s=10)
    m = measure(c.fn, rule, clock=c)
    assert m["warmup_runs"] == 3 and len(m["samples_s"]) == 20 and m["stopped_by"] == "min_reached"
    assert all(s == pytest.approx(0.001) for s in m["samples_s"])


def test_stopping_rule_min_time_dominates_and_warmup_by_time():
    c = FakeClock(0.01)
    rule = StopRule(warmup_runs=1, warmup_s=0.05, min_runs=5, min_s=0.2, max_s=10)
    m = measure(c.fn, rule, clock=c)
    assert m["warmup_runs"] == 5  # 5 x 10 ms reach the 50 ms warm-up time
    assert len(m["samples_s"]) == 20  # 20 x 10 ms reach min_s
    assert m["stopped_by"] == "min_reached"


def test_stopping_rule_capped_by_max_time():
    c = FakeClock(0.5)
    rule = StopRule(warmup_runs=1, warmup_s=0.0, min_runs=100, min_s=0.0, max_s=2.0, floor_runs=3)
    m = measure(c.fn, rule, clock=c)
    assert len(m["samples_s"]) == 4 and m["stopped_by"] == "max_s"
    # the cap never leaves fewer than floor_runs samples, even when one call exceeds max_s
    c = FakeClock(5.0)
    m = measure(c.fn, rule, clock=c)
    assert len(m["samples_s"]) == 3 and m["stopped_by"] == "max_s"


def test_stopping_rule_warmup_capped():
    c = FakeClock(1.0)
    rule = StopRule(warmup_runs=50, warmup_s=0.0, max_warmup_s=3.0, min_runs=2, min_s=0.0, max_s=100)
    m = measure(c.fn, rule, clock=c)
    assert m["warmup_runs"] == 3 and len(m["samples_s"]) == 2


def test_stop_rule_rejects_bad_values():
    with pytest.raises(ValueError, match="min_runs"):
        StopRule(min_runs=0)
    with pytest.raises(ValueError, match="max_s"):
        StopRule(max_s=-1)


def test_inject_delay_parsing():
    v = "drift:onnxruntime:int8-static=5, *:torch:fp32=1.5"
    assert parse_inject(v) == [("drift", "onnxruntime", "int8-static", 5.0), ("*", "torch", "fp32", 1.5)]
    assert injected_delay_ms("drift", "onnxruntime", "int8-static", v) == 5.0
    assert injected_delay_ms("raw-only", "torch", "fp32", v) == 1.5
    assert injected_delay_ms("raw-only", "onnxruntime", "fp32", v) == 0.0
    assert injected_delay_ms("drift", "torch", "fp32", "") == 0.0
    for bad in ("drift=5", "drift:torch:fp32=x", "a:b:c=-1"):
        with pytest.raises(ValueError):
            parse_inject(bad)
