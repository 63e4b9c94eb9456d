import math

import numpy as np
import pytest

from drift_edge import retention as R
from drift_edge.errors import BadInput
from drift_edge.retention import retention as point_retention


def test_wilson_interval_known_values():
    # 8 of 10: the textbook Wilson 95 % interval (0.490, 0.943)
    lo, hi = R.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4901625, abs=1e-6) and hi == pytest.approx(0.9433178, abs=1e-6)
    # 0 of 10: lower end exactly 0, upper end z^2 / (n + z^2)
    z2 = 1.959963984540054 ** 2
    assert R.wilson_interval(0, 10) == (0.0, pytest.approx(z2 / (10 + z2)))
    assert R.wilson_interval(10, 10) == (pytest.approx(10 / (10 + z2)), 1.0)
    # symmetric in k <-> n - k, narrower with n, wider with the confidence
    a, b = R.wilson_interval(3, 20), R.wilson_interval(17, 20)
    assert a[0] == pytest.approx(1 - b[1]) and a[1] == pytest.approx(1 - b[0])
    assert np.diff(R.wilson_interval(300, 2000)) < np.diff(R.wilson_interval(30, 200))
    assert np.diff(R.wilson_interval(30, 200, 0.99)) > np.diff(R.wilson_interval(30, 200, 0.95))
    with pytest.raises(BadInput):
        R.wilson_interval(11, 10)


def test_mcnemar_exact_small_tables_by_hand():
    assert R.mcnemar_exact(0, 0) == 1.0
    assert R.mcnemar_exact(0, 6) == pytest.approx(2 / 64)           # 2 * (1/2)^6
    assert R.mcnemar_exact(6, 0) == R.mcnemar_exact(0, 6)
    assert R.mcnemar_exact(1, 5) == pytest.approx(2 * 7 / 64)       # 2 * (1 + 6) / 2^6
    assert R.mcnemar_exact(2, 2) == 1.0                             # capped at 1
    assert R.mcnemar_exact(0, 1) == 1.0
    # Cavo et al. (2012) table used by Fagerland et al.: b=6, c=16, exact conditional p = 0.0525
    assert R.mcnemar_exact(6, 16) == pytest.approx(2 * 110056 / 2 ** 22)
    assert R.mcnemar_exact(6, 16) == pytest.approx(0.0525, abs=5e-5)


def test_binomial_tail_log_space_matches_exact(monkeypatch):
    exact = [R.binom_half_cdf(k, 3001) for k in (1400, 1480, 1500, 1550)]
    monkeypatch.setattr(R, "EXACT_MAX", 10)
    approx = [R.binom_half_cdf(k, 3001) for k in (1400, 1480, 1500, 1550)]
    assert approx == pytest.approx(exact, rel=1e-9)
    assert R.binom_half_cdf(0, 40) == pytest.approx(2.0 ** -40)
    assert R.binom_half_cdf(-1, 5) == 0.0 and R.binom_half_cdf(5, 5) == 1.0


def test_paired_difference_interval_published_example():
    # Fagerland, Lydersen & Laake, "Statistical Analysis of Contingency Tables", ch. 8: Cavo et al.
    # table [[59, 6], [16, 80]], Newcombe square-and-add interval -0.0621 (-0.1186 to -0.0046)
    lo, hi = R.paired_difference_ci(59, 6, 16, 80)
    assert lo == pytest.approx(-0.1186, abs=5e-5) and hi == pytest.approx(-0.0046, abs=5e-5)
    # identical predictions: a symmetric interval around 0 that shrinks like 1/n (the
    # continuity-corrected phi keeps it from collapsing)
    lo0, hi0 = R.paired_difference_ci(90, 0, 0, 10)
    assert lo0 == pytest.approx(-hi0) and 0 < hi0 < 0.05
    assert R.paired_difference_ci(900, 0, 0, 100)[1] == pytest.approx(hi0 / 10, rel=0.05)
    # swapping the roles of the models mirrors the interval
    lo2, hi2 = R.paired_difference_ci(59, 16, 6, 80)
    assert lo2 == pytest.approx(-hi) and hi2 == pytest.approx(-lo)


def test_kl_of_identical_logits_is_zero_and_known_value():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(20, 3))
    assert np.allclose(R.kl_from_logits(z, z), 0.0)
    assert np.allclose(R.kl_from_logits(z, z + 5.0), 0.0)           # softmax is shift invariant
    # p = (1/2, 1/2), q = (e/(1+e), 1/(1+e)): KL = log 2 ... by hand
    q1 = math.e / (1 + math.e)
    want = 0.5 * math.log(0.5 / q1) + 0.5 * math.log(0.5 / (1 - q1))
    assert R.kl_from_logits([[0.0, 0.0]], [[1.0, 0.0]])[0] == pytest.approx(want)


def _logits_for(ref_right, var_right, y):
    """Two-class logits whose argmax is right/wrong as asked."""
    def make(right):
        pred = np.where(right, y, 1 - y)
        z = np.zeros((len(y), 2))
        z[np.arange(len(y)), pred] = 2.0
        return z
    return make(ref_right), make(var_right)


def _table(n11, b, c, n00, seed=0):
    ref = np.array([1] * n11 + [1] * b + [0] * c + [0] * n00, bool)
    var = np.array([1] * n11 + [0] * b + [1] * c + [0] * n00, bool)
    y = np.random.default_rng(seed).integers(0, 2, len(ref))
    return (*_logits_for(ref, var, y), y)


def test_compare_counts_and_point_figures():
    ref, var, y = _table(50, 7, 3, 40)
    r = R.compare(ref, var, y, 2, tolerance_pts=1.0)
    assert (r.both_right, r.b, r.c, r.both_wrong, r.n) == (50, 7, 3, 40, 100)
    assert r.reference_accuracy == 0.57 and r.accuracy == 0.53
    assert r.drop == pytest.approx(0.04) and r.accuracy_delta == pytest.approx(-0.04)
    assert r.top1_agreement == 0.9 and r.mcnemar_p == pytest.approx(R.mcnemar_exact(7, 3))
    assert r.accuracy_ci == R.wilson_interval(53, 100) and r.drop_ci == R.paired_difference_ci(50, 7, 3, 40)
    d = r.to_dict()
    assert d["drop_pts"] == pytest.approx(4.0) and d["b"] == 7 and isinstance(d["drop_ci"], list)
    assert "drop" in r.summary() and d["verdict"] == r.verdict
    # the old point API still gives the same numbers
    old = point_retention(ref, var, y, 2)
    assert old["accuracy"] == r.accuracy and old["accuracy_delta"] == pytest.approx(r.accuracy_delta)
    assert old["top1_agreement"] == r.top1_agreement and old["n_samples"] == 100
    with pytest.raises(BadInput):
        R.compare(ref, var[:5], y)


def test_verdicts_for_constructed_cases():
    # identical models: ok; on 200 samples that does not yet show the drop is below 1 pt
    # (interval +-1.8 pts), on 2,000 it does
    ref, var, y = _table(180, 0, 0, 20)
    r = R.compare(ref, var, y, tolerance_pts=1.0)
    assert r.verdict == "ok" and not r.equivalent and r.n_to_decide is None and r.kl_mean == pytest.approx(0.0)
    ref, var, y = _table(1800, 0, 0, 200)
    assert R.compare(ref, var, y, tolerance_pts=1.0).equivalent
    # a drop of 0.5 pts on 200 samples: within a 1-pt tolerance -> ok, though not proven
    ref, var, y = _table(178, 2, 1, 19)
    r = R.compare(ref, var, y, tolerance_pts=1.0)
    assert r.verdict == "ok" and not r.equivalent
    # 3 pts drop on 100 samples (b=4, c=1): beyond tolerance, not significant -> inconclusive
    ref, var, y = _table(80, 4, 1, 15)
    r = R.compare(ref, var, y, tolerance_pts=1.0)
    assert r.drop == pytest.approx(0.03) and r.mcnemar_p > 0.05 and r.verdict == "inconclusive"
    assert r.n_to_decide is not None and r.n_to_decide > 100
    # ... and at the n it names, the same proportions do fail
    s = r.n_to_decide / 100
    cells = [round(v * s) for v in (80, 4, 1, 15)]
    assert R.verdict(*cells, tolerance=0.01) == "failed-tolerance"
    s_below = (r.n_to_decide * 0.95) / 100
    assert R.verdict(*[round(v * s_below) for v in (80, 4, 1, 15)], tolerance=0.01) != "failed-tolerance"
    # 10 pts drop on 1000 samples, every flip one way: failed
    ref, var, y = _table(800, 100, 0, 100)
    r = R.compare(ref, var, y, tolerance_pts=1.0)
    assert r.verdict == "failed-tolerance" and r.drop_ci[0] > 0.01 and r.mcnemar_p < 1e-20 and r.n_to_decide is None
    # significant drop (McNemar) whose interval still reaches below the tolerance: inconclusive
    ref, var, y = _table(900, 20, 5, 75)
    r = R.compare(ref, var, y, tolerance_pts=1.0)
    assert r.mcnemar_p < 0.05 and r.drop == pytest.approx(0.015) and r.drop_ci[0] < 0.01
    assert r.verdict == "inconclusive"
    # an improvement is never a failure
    ref, var, y = _table(800, 0, 100, 100)
    assert R.compare(ref, var, y, tolerance_pts=0.0).verdict == "ok"
    # no tolerance, no verdict
    assert R.compare(ref, var, y).verdict is None


def test_zero_tolerance_reads_significantly_worse():
    # b=6, c=0 on 100: p = 1/32 < 0.05 and the interval of the drop excludes 0
    assert R.verdict(90, 6, 0, 4, tolerance=0.0) == "failed-tolerance"
    # b=5, c=0: p = 1/16 > 0.05 -> not established
    assert R.verdict(90, 5, 0, 5, tolerance=0.0) == "inconclusive"
