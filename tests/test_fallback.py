"""The accuracy-aware int8 fallback (drift_edge.quantize.fallback) and the accuracy-aware
activation choice, on constructed builds: no model, any host (the activation choice times a
one-node graph; nothing asserts its timing)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from drift_edge.backends.onnxruntime.activation import choose_activation, pick_activation
from drift_edge.quantize.settings import TimingPlan
from drift_edge.quantize.fallback import Attempt, climb, ladder, mean_kl, rank_layers


@dataclass
class FakeBuild:
    attempt: Attempt
    drop: float


def drops_by_label(table: dict[str, float], default: float = 2.0):
    """A build function whose drop (points) is looked up by the attempt's label."""
    calls = []

    def build(att: Attempt) -> FakeBuild:
        calls.append(att)
        return FakeBuild(att, table.get(att.label, default))
    return build, calls


def run(first_drop, table, *, runtime="onnxruntime", saturates=True, ranked=(), named=("head",), budget_s=60.0):
    build, calls = drops_by_label(table)
    stages = ladder(runtime, saturates=saturates, ranked=lambda best: list(ranked), named_scopes=named)
    first = FakeBuild(Attempt(activation="uint8" if runtime == "onnxruntime" else None, reduce_range=saturates),
                      first_drop)
    chosen, builds, why = climb(first, build, lambda b: b.drop <= 1.0, lambda b: b.drop, stages, budget_s=budget_s)
    return chosen, builds, why, calls


def test_first_calibration_within_tolerance_ends_the_fallback():
    chosen, builds, why, calls = run(2.0, {"percentile 99.9 calibration": 0.4})
    assert [b.attempt.label for b in builds] == ["default", "percentile 99.99 calibration",
                                                  "percentile 99.9 calibration"]
    assert chosen.attempt.calibration == "percentile" and chosen.attempt.percentile == 99.9
    assert chosen.attempt.excluded == () and "first attempt within the tolerance" in why


def test_stages_run_cheapest_first_and_build_on_the_best_so_far():
    table = {"percentile 99.9 calibration": 1.5, "int8 activations": 1.8}
    chosen, builds, _, _ = run(2.0, table, ranked=["enc_x.stem.0", "head.0"])
    stages = [b.attempt.stage for b in builds]
    assert stages == sorted(stages, key=["default", "calibration", "activation", "weights",
                                         "sensitive-layers", "named-scopes"].index)
    later = [b.attempt for b in builds if b.attempt.stage != "calibration" and b.attempt.stage != "default"]
    assert all(a.calibration == "percentile" and a.percentile == 99.9 for a in later)   # the best so far


def test_saturating_host_tries_uint8_weights_without_reduce_range():
    _, builds, _, _ = run(2.0, {"uint8 weights, 8-bit without saturation (U8U8)": 0.2})
    att = builds[-1].attempt
    assert att.stage == "weights" and att.weight == "uint8" and att.reduce_range is False


def test_exact_host_tries_reduce_range_not_uint8_weights():
    _, builds, _, _ = run(2.0, {"7-bit weights (reduce_range)": 0.2}, saturates=False)
    weights = [b.attempt for b in builds if b.attempt.stage == "weights"]
    assert weights[0].reduce_range is True and all(a.weight == "int8" for a in weights)


def test_ranked_layers_are_kept_in_float_one_more_at_a_time():
    chosen, builds, _, _ = run(2.0, {}, ranked=["enc_x.stem.0", "enc_x.stages.3.0.residual.3", "head.0", "x"],
                               named=("head",))
    layers = [b.attempt.excluded for b in builds if b.attempt.stage == "sensitive-layers"]
    assert layers == [("enc_x.stem.0",), ("enc_x.stem.0", "enc_x.stages.3.0.residual.3"),
                      ("enc_x.stem.0", "enc_x.stages.3.0.residual.3", "head.0")]        # at most three
    assert builds[-1].attempt.stage == "named-scopes" and "head" in builds[-1].attempt.excluded


def test_nothing_within_tolerance_keeps_the_smallest_drop_earliest_on_a_tie():
    table = {"percentile 99.99 calibration": 1.2, "entropy calibration": 1.2}
    chosen, builds, why, _ = run(2.0, table)
    assert chosen.attempt.label == "percentile 99.99 calibration" and "no attempt within" in why
    assert len(builds) > 5


def test_time_limit_stops_the_fallback_with_the_best_so_far():
    chosen, builds, why, _ = run(2.0, {"percentile 99.99 calibration": 1.5}, budget_s=0.0)
    assert builds == [chosen] and "time limit" in why


def test_torchscript_ladder_has_no_activation_or_onnx_weight_steps():
    _, builds, _, _ = run(2.0, {}, runtime="torchscript")
    assert {b.attempt.stage for b in builds} == {"default", "calibration", "named-scopes"}
    assert [b.attempt.label for b in builds if b.attempt.stage == "calibration"] == [
        "histogram calibration", "moving-average MinMax calibration"]


def test_rank_layers_orders_by_measured_kl_and_drops_layers_that_do_not_help():
    ref = np.array([[2.0, 0.0], [0.0, 2.0], [1.0, 0.0]])
    noise = {"a": 0.5, "b": 0.05, "c": 0.9}        # the error left when that scope alone is float

    def logits_of(att):
        err = min([noise[s] for s in att.excluded] or [0.8])
        return ref + np.array([[-err, err]])
    out = rank_layers(["a", "b", "c"], logits_of, Attempt(), ref)
    assert [r["scope"] for r in out["layers"]] == ["b", "a"]          # c makes it worse: not ranked
    assert out["measured"] == out["of"] == 3 and out["base_kl"] > out["layers"][0]["kl"]
    assert mean_kl(ref, ref) == pytest.approx(0.0, abs=1e-12)


def test_rank_layers_stops_at_its_time_limit():
    out = rank_layers(["a", "b"], lambda att: np.zeros((2, 2)), Attempt(), np.zeros((2, 2)), budget_s=-1.0)
    assert out["measured"] == 0 and out["of"] == 2


def test_attempt_calibration_key_separates_range_settings():
    keys = {Attempt().calibration_key, Attempt(calibration="percentile", percentile=99.9).calibration_key,
            Attempt(calibration="percentile", percentile=99.99).calibration_key,
            Attempt(moving_average=True).calibration_key, Attempt(excluded=("head",)).calibration_key}
    assert len(keys) == 4          # excluded scopes do not change the activation ranges


# --------------------------------------------------------------------------- accuracy-aware auto
P50 = {"uint8": 0.70, "int8": 1.00}
CONVS = {"uint8": 0, "int8": 5}


def test_faster_activation_beyond_tolerance_is_not_chosen():
    chosen, why = pick_activation(P50, CONVS, tie_margin=0.05, default="uint8",
                                  drops={"uint8": 2.1, "int8": 0.4}, tolerance_pts=1.0)
    assert chosen == "int8" and "not chosen: uint8 drop 2.10 pts" in why


def test_faster_activation_within_tolerance_is_chosen():
    chosen, why = pick_activation(P50, CONVS, tie_margin=0.05, default="int8",
                                  drops={"uint8": 0.5, "int8": 0.1}, tolerance_pts=1.0)
    assert chosen == "uint8" and "every type within" in why


def test_no_activation_within_tolerance_falls_back_to_speed_and_says_the_fallback_follows():
    chosen, why = pick_activation(P50, CONVS, tie_margin=0.05, default="int8",
                                  drops={"uint8": 2.0, "int8": 1.9}, tolerance_pts=1.0)
    assert chosen == "uint8" and "no type within" in why and "fallback follows" in why


def test_without_drops_the_choice_is_speed_alone():
    assert pick_activation(P50, CONVS, tie_margin=0.05, default="int8")[0] == "uint8"


def _identity_onnx(dst):
    import onnx
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 6, 4, 4])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 6, 4, 4])
    g = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "g", [x], [y])
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)]), str(dst))


@pytest.mark.parametrize("first_drop, evaluated", [(0.4, 1), (2.5, 2)])
def test_choose_activation_evaluates_the_slower_type_only_when_the_faster_loses_accuracy(
        tmp_path, first_drop, evaluated):
    calls = []

    def drop_of(path):
        calls.append(path.name)
        return first_drop if len(calls) == 1 else 0.2

    chosen, path, rec = choose_activation(lambda act, dst: _identity_onnx(dst), tmp_path,
                                          np.zeros((2, 6, 4, 4), np.float32),
                                          TimingPlan(rounds=1, runs_per_round=1, warmup=0),
                                          drop_of=drop_of, tolerance_pts=1.0)
    assert len(calls) == evaluated and path.is_file()
    drops = rec["accuracy_drop_pts"]
    assert set(drops) == {"uint8", "int8"} and sum(v is not None for v in drops.values()) == evaluated
    if evaluated == 1:
        assert drops[chosen] == 0.4 and "was not evaluated" in rec["how"]
    else:
        assert drops[chosen] == 0.2 and "not chosen" in rec["how"]


def test_one_tolerance_rule_decides_the_verdict_and_every_runtimes_fallback():
    """ONNX Runtime, TorchScript and PT2E fall back when ``passes`` fails; OpenVINO when the verdict
    is not ``ok``: for every paired table they are the same rule (retention.within_tolerance)."""
    from drift_edge.quantize.ladder import passes
    from drift_edge.retention import verdict
    n = 400
    for tol_pts in (0.5, 1.0, 2.0):
        for b in range(0, 14):
            for c in range(0, 6):
                acc_ref, acc_var = (200 + b) / n, (200 + c) / n        # b: only fp32 right, c: only int8 right
                ok = verdict(200, b, c, n - 200 - b - c, tol_pts / 100) == "ok"
                assert passes(acc_var - acc_ref, tol_pts) == ok, (tol_pts, b, c)
