"""A latency of a runtime built for another CPU family (ExecuTorch + XNNPACK for Arm) measured on
x86 is shown and never judged by a budget; measured on the target it is judged like any other."""
from __future__ import annotations

import pytest

from drift_edge.check import evaluate, exit_code
from drift_edge.check.verdicts import FAIL, NO_BUDGET, PASS
from drift_edge.profiles import parse_profile

PROFILE = {"preset": "edge", "threads": [1], "archs": ["drift"],
           "variants": ["executorch:fp32", "executorch:int8-static"],
           "budgets": [{"kind": "absolute", "name": "pte", "variant": "executorch:int8-static", "p50_ms": 40.0},
                       {"kind": "relative", "name": "pte-int8", "variant": "executorch:int8-static",
                        "reference": "executorch:fp32", "max_ratio": 0.5}]}


def _doc(machine: str, int8_ms: float, note: bool = True) -> dict:
    def rec(precision, ms):
        r = {"arch": "drift", "preset": "edge", "runtime": "executorch", "precision": precision, "threads": 1,
             "batch": 1, "p50_ms": ms, "p90_ms": ms * 1.1, "round_p50_ms": [ms], "round_p90_ms": [ms * 1.1],
             "status": "ok", "noisy": False}
        if note and machine == "x86_64":
            r["latency_note"] = "x86 XNNPACK, not the Arm target"
        return r
    return {"schema_version": 1, "host": {"machine": machine, "isa": {"avx2": machine == "x86_64",
                                                                     "asimd": machine == "aarch64"}},
            "results": [rec("fp32", 100.0), rec("int8-static", int8_ms)]}


@pytest.mark.parametrize("note", [True, False])   # False: results of a bench that wrote no label
def test_an_x86_latency_of_an_arm_runtime_is_shown_not_judged(note):
    verdicts = evaluate(parse_profile(PROFILE, "arm.toml"), _doc("x86_64", 90.0, note))
    assert verdicts and all(v.verdict == NO_BUDGET for v in verdicts)
    assert all("measured off target" in v.note for v in verdicts)
    assert exit_code(verdicts) == 0


def test_on_the_target_the_same_budget_is_judged():
    p = parse_profile(PROFILE, "arm.toml")
    assert {v.verdict for v in evaluate(p, _doc("aarch64", 30.0))} == {PASS}
    bad = evaluate(p, _doc("aarch64", 90.0))
    assert {v.verdict for v in bad} == {FAIL} and exit_code(bad) == 1
