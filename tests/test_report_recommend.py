"""Recommendation logic, Pareto front and result merging on constructed cases (no files, no bench)."""
import pytest

from drift_edge.errors import BadInput
from drift_edge.report import Candidate, Constraint, merge_results, recommend
from drift_edge.report.plots import pareto_front
from drift_edge.report.constraints import resolve_profiles
from drift_edge.report.recommend import (LATENCY_ONLY_LABEL, MEETS, MISSES_ACCURACY, MISSES_BOTH, MISSES_LATENCY,
                                         NO_CANDIDATE, decide, explain)


def C(name, p50, delta=0.0, status="ok", p90=None):
    return Candidate(name=name, p50_ms=p50, accuracy_delta=delta, status=status, p90_ms=p90)


def test_fastest_that_meets_both():
    cands = [C("slow-fp32", 9.0), C("ok-int8", 3.0, -0.004), C("mid", 5.0, 0.0), C("too-slow", 20.0)]
    r = recommend(cands, latency_budget_ms=6.0, accuracy_tolerance_pts=1.0)
    assert r.meets and r.choice.name == "ok-int8"
    assert r.over_budget_ms is None and r.over_tolerance_pts is None
    assert "3.00 ms within the 6.00 ms budget" in r.reason and "0.40 pts" in r.reason
    assert not r.latency_only


def test_accuracy_tolerance_excludes_fast_but_inaccurate():
    cands = [C("fast-but-lossy", 1.0, -0.03), C("accurate", 4.0, -0.005), C("reference", 8.0, 0.0)]
    r = recommend(cands, latency_budget_ms=10.0, accuracy_tolerance_pts=1.0)
    assert r.meets and r.choice.name == "accurate"
    assert "fast-but-lossy" in r.reason and "3.00 pts" in r.reason
    # with a looser tolerance the fast one wins
    r2 = recommend(cands, latency_budget_ms=10.0, accuracy_tolerance_pts=5.0)
    assert r2.choice.name == "fast-but-lossy"
    # an accuracy gain is no drop
    r3 = recommend([C("better", 2.0, +0.02)], latency_budget_ms=10.0, accuracy_tolerance_pts=0.0)
    assert r3.meets


def test_none_meets_latency_gives_closest_and_by_how_much():
    cands = [C("a", 5.0), C("b", 3.0, -0.002), C("lossy-fast", 1.5, -0.10)]
    r = recommend(cands, latency_budget_ms=2.0, accuracy_tolerance_pts=1.0)
    assert not r.meets
    assert r.choice.name == "b"  # the fastest accurate one, not the lossy one under budget
    assert r.over_budget_ms == pytest.approx(1.0)
    assert "1.00 ms (50 %) over budget" in r.reason and "closest: b" in r.reason


def test_none_meets_tolerance_within_budget_gives_smallest_loss():
    cands = [C("x", 1.0, -0.05), C("y", 2.0, -0.02), C("z", 30.0, 0.0)]
    r = recommend(cands, latency_budget_ms=5.0, accuracy_tolerance_pts=1.0)
    # z is accurate but over budget: the closest is the accurate-enough one? z misses latency by 25 ms,
    # so the accurate pool picks z and reports the latency gap
    assert not r.meets and r.choice.name == "z" and r.over_budget_ms == pytest.approx(25.0)
    r2 = recommend(cands[:2], latency_budget_ms=5.0, accuracy_tolerance_pts=1.0)
    assert not r2.meets and r2.choice.name == "y"
    assert r2.over_tolerance_pts == pytest.approx(1.0)
    assert "2.00 pts, 1.00 pts beyond tolerance" in r2.reason


def test_none_meets_either():
    cands = [C("p", 10.0, -0.05), C("q", 4.0, -0.20)]
    r = recommend(cands, latency_budget_ms=2.0, accuracy_tolerance_pts=1.0)
    assert not r.meets and r.choice is not None
    assert r.over_budget_ms > 0 and r.over_tolerance_pts > 0
    assert "over budget" in r.reason and "beyond tolerance" in r.reason


def test_failed_variants_are_never_chosen():
    cands = [C("broken", 0.5, 0.0, status="failed-validation"), C("err", 0.4, status="failed"),
             C("tol", 0.6, -0.2, status="failed-tolerance"), C("good", 2.0)]
    r = recommend(cands, latency_budget_ms=5.0, accuracy_tolerance_pts=50.0)
    assert r.choice.name == "good"
    assert len(r.excluded) == 3
    none = recommend(cands[:2], latency_budget_ms=5.0)
    assert none.choice is None and not none.meets and "no usable variant" in none.reason


def test_random_init_recommends_on_latency_only():
    cands = [C("lossy-fast", 1.0, -0.30), C("slow", 4.0, 0.0), C("broken", 0.2, status="failed-validation"),
             C("tol-failed", 0.8, -0.4, status="failed-tolerance")]
    r = recommend(cands, latency_budget_ms=5.0, accuracy_tolerance_pts=1.0, accuracy_known=False)
    assert r.latency_only and r.meets
    # accuracy is not judged (the -0.30 delta is ignored), but a status that is not ok never is chosen
    assert r.choice.name == "lossy-fast"
    assert LATENCY_ONLY_LABEL in r.reason
    assert "accuracy drop" not in r.reason


def test_inconclusive_and_failed_tolerance_are_shown_not_recommended():
    why = "inconclusive: drop +1.20 pts [-0.30, +2.70], McNemar p=0.21; n ≈ 8,400 would decide"
    cands = [Candidate("fast-inconclusive", 0.5, -0.012, status="inconclusive", note=why),
             Candidate("faster-failed", 0.3, -0.05, status="failed-tolerance", note="failed tolerance: drop +5.00 pts"),
             Candidate("ok-int8", 1.0, -0.002, drop_ci_pts=(-0.4, 0.8)),
             Candidate("fp32", 3.0, 0.0)]
    d = decide(cands, latency_budget_ms=10.0, accuracy_tolerance_pts=50.0)
    assert d.choice.name == "ok-int8" and d.meets
    # both excluded ones were faster: listed fastest first, with why
    assert [c.name for c in d.excluded_faster] == ["faster-failed", "fast-inconclusive"]
    text = explain(d)
    assert "not recommended although faster: faster-failed at 0.300 ms (failed tolerance: drop +5.00 pts)" in text
    assert f"fast-inconclusive at 0.500 ms ({why})" in text
    assert "accuracy drop 0.20 pts [-0.40, +0.80] within the 50.00 pts tolerance" in text
    # the same holds when accuracy is unknown: status decides eligibility, not the tolerance
    d2 = decide(cands, latency_budget_ms=10.0, accuracy_tolerance_pts=1.0, accuracy_known=False)
    assert d2.choice.name == "ok-int8" and len(d2.excluded) == 2
    # a slower excluded variant is not "passed over"
    d3 = decide([Candidate("slow-inc", 9.0, status="inconclusive"), Candidate("ok", 2.0)], latency_budget_ms=None)
    assert d3.excluded_faster == () and "not recommended" not in explain(d3)
    # nothing eligible: the excluded ones are still named
    d4 = decide(cands[:2], latency_budget_ms=10.0)
    assert d4.outcome == NO_CANDIDATE and "not recommended: faster-failed" in explain(d4)


def test_p90_metric_and_bad_arguments():
    cands = [C("steady", 3.0, p90=3.2), C("jittery", 2.0, p90=9.0)]
    assert recommend(cands, latency_budget_ms=5.0, metric="p50_ms").choice.name == "jittery"
    r = recommend(cands, latency_budget_ms=5.0, metric="p90_ms")
    assert r.choice.name == "steady" and "p90 3.20 ms" in r.reason
    with pytest.raises(ValueError):
        recommend(cands, latency_budget_ms=0)
    with pytest.raises(ValueError):
        recommend(cands, latency_budget_ms=1, metric="mean")
    with pytest.raises(ValueError):
        recommend(cands, latency_budget_ms=1, accuracy_tolerance_pts=-1)


@pytest.mark.parametrize("cands,budget,tol,outcome,choice,over_ms,over_pts", [
    ([C("a", 3.0), C("b", 1.0, -0.02)], 5.0, 1.0, MEETS, "a", None, None),
    ([C("a", 9.0), C("b", 7.0, -0.001)], 5.0, 1.0, MISSES_LATENCY, "b", 2.0, None),
    ([C("a", 1.0, -0.05), C("b", 2.0, -0.03), C("c", 9.0, -0.04)], 5.0, 1.0, MISSES_ACCURACY, "b", None, 2.0),
    ([C("a", 10.0, -0.05), C("b", 4.0, -0.20)], 2.0, 1.0, MISSES_BOTH, "a", 8.0, 4.0),
    ([C("x", 1.0, status="failed")], 5.0, 1.0, NO_CANDIDATE, None, None, None),
])
def test_decide_says_which_target_the_choice_misses_and_by_how_much(cands, budget, tol, outcome, choice,
                                                                     over_ms, over_pts):
    d = decide(cands, latency_budget_ms=budget, accuracy_tolerance_pts=tol)
    assert d.outcome == outcome and d.meets == (outcome == MEETS)
    assert (d.choice.name if d.choice else None) == choice
    assert d.over_budget_ms == (None if over_ms is None else pytest.approx(over_ms))
    assert d.over_tolerance_pts == (None if over_pts is None else pytest.approx(over_pts))


def test_decide_lists_the_faster_candidates_fastest_first():
    cands = [C("mid-lossy", 2.0, -0.05), C("ok", 3.0, 0.0), C("fastest-lossy", 1.0, -0.09), C("slow", 8.0)]
    d = decide(cands, latency_budget_ms=10.0, accuracy_tolerance_pts=1.0)
    assert d.choice.name == "ok" and d.n_meeting == 2
    assert [c.name for c in d.faster] == ["fastest-lossy", "mid-lossy"]
    assert "2 faster variant(s) miss the accuracy tolerance (fastest: fastest-lossy at 1.00 ms, drop 9.00 pts)" \
        in explain(d)


def test_recommend_is_the_decision_worded_by_explain():
    cases = [([C("a", 3.0), C("b", 1.0, -0.02)], dict(latency_budget_ms=5.0, accuracy_tolerance_pts=1.0)),
             ([C("p", 10.0, -0.05), C("q", 4.0, -0.20)], dict(latency_budget_ms=2.0, accuracy_tolerance_pts=1.0)),
             ([C("r", 1.0, -0.3)], dict(latency_budget_ms=None, accuracy_known=False))]
    for cands, kw in cases:
        d, r = decide(cands, **kw), recommend(cands, **kw)
        assert r.reason == explain(d) and r.meets == d.meets and r.choice == d.choice
        assert (r.over_budget_ms, r.over_tolerance_pts, r.considered, r.latency_only) == \
            (d.over_budget_ms, d.over_tolerance_pts, d.considered, d.latency_only)
        assert r.excluded == list(d.excluded)


def test_resolve_profiles_plain_values():
    cs, notes = resolve_profiles([{"profile": "edge", "latency_budget_ms": 5, "accuracy_tolerance_pts": 1,
                                   "threads": [1, 2]}, Constraint("c2", 3.0)])
    assert [c.profile for c in cs] == ["edge", "c2"] and cs[0].threads == (1, 2) and notes == []
    with pytest.raises(ValueError):
        resolve_profiles([{"latency_budget_ms": 5, "tolerance": 1}])
    assert resolve_profiles(None) == ([], [])


def test_pareto_front():
    pts = [(1.0, -5.0), (2.0, -1.0), (3.0, -2.0), (4.0, 0.0), (5.0, 0.0), (0.5, -10.0)]
    assert pareto_front(pts) == [5, 0, 1, 3]
    assert pareto_front([]) == []


def _doc(hostname, cpu, results):
    return {"schema_version": 1, "host": {"hostname": hostname, "cpu_model": cpu, "cores_logical": 2,
                                          "cores_physical": 1, "isa": {"avx2": True}},
            "settings": {}, "results": results}


def _r(arch, threads, p50):
    return {"arch": arch, "preset": "tiny", "runtime": "torch", "precision": "fp32", "threads": threads,
            "batch": 1, "p50_ms": p50}


def test_merge_keys_hosts_by_cpu_and_class_and_supersedes_repeats():
    a1 = _doc("box", "Xeon", [_r("drift", 1, 5.0), _r("drift", 2, 3.0)])
    a2 = _doc("box", "Xeon", [_r("drift", 1, 4.0)])          # same machine, re-measured
    b = _doc("box", "EPYC", [_r("drift", 1, 7.0)])           # same hostname, other hardware
    m = merge_results([("a1.json", a1), ("a2.json", a2), ("b.json", b)])
    xeon, epyc = "Xeon (avx2, 2 cores)", "EPYC (avx2, 2 cores)"
    assert list(m["hosts"]) == [xeon, epyc]
    assert m["hosts"][epyc]["cpu_model"] == "EPYC"
    assert m["superseded"] == 1
    by = {(r["host"], r["threads"]): r for r in m["results"]}
    assert len(m["results"]) == 3
    assert by[(xeon, 1)]["p50_ms"] == 4.0 and by[(xeon, 1)]["source"] == "a2.json"
    assert by[(epyc, 1)]["p50_ms"] == 7.0
    with pytest.raises(BadInput):
        merge_results([])


def test_own_budget_breaches_and_no_latency_target():
    cands = [Candidate("fast-but-regressed", 1.0, 0.0, breaches=("int8/fp32 3.40x > 3.00x",)),
             Candidate("ok", 2.0, 0.0)]
    r = recommend(cands, latency_budget_ms=None, accuracy_tolerance_pts=1.0)
    assert r.meets and r.choice.name == "ok" and "no absolute latency target" in r.reason
    r2 = recommend(cands[:1], latency_budget_ms=None, accuracy_tolerance_pts=1.0)
    assert not r2.meets and r2.choice.name == "fast-but-regressed"
    assert "3.40x > 3.00x" in r2.reason and r2.over_budget_ms is None


def test_a_gain_is_written_with_its_sign_beside_its_interval():
    from dataclasses import replace

    from drift_edge.report.recommend import _signed_drop
    gain = Candidate("raw-only openvino int8-static", 5.0, 0.0064, drop_ci_pts=(-1.25, -0.04))
    assert _signed_drop(gain) == "-0.64 pts (a gain)"
    assert _signed_drop(replace(gain, accuracy_delta=-0.002)) == "0.20 pts"
    assert _signed_drop(replace(gain, accuracy_delta=0.0)) == "0.00 pts"
