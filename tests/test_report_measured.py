"""The report judges accuracy by what the run measured (the robustness stage's deploy-session
predictions), never by a manifest claim that a measurement contradicts."""
import pytest

from drift_edge.report.measured import CLAIMED, CONTRADICTED, MEASURED, apply_measured
from drift_edge.report.variants import MeasuredVariant
from drift_edge.robustness import evaluate_predictions, validate_robustness

import numpy as np

N = 2000


def claimed_int8(**kw):
    """An int8 variant whose manifest claims 94.5 % accuracy and a 0.45-point gain."""
    v = MeasuredVariant(host="h", preset="tiny", arch="drift", runtime="onnxruntime", precision="int8-static",
                        weights="trained", accuracy=0.945, accuracy_delta=0.0045,
                        retention={"both_right": 1880, "b": 4, "c": 13, "both_wrong": 103, "n": 2000,
                                   "tolerance_pts": 1.0, "drop_pts": -0.45})
    for k, x in kw.items():
        setattr(v, k, x)
    return v


def robustness_doc(int8_right: np.ndarray, fp32_right: np.ndarray) -> dict:
    """A robustness document of one clean perturbation from per-sample correctness."""
    from drift_edge.perturb import Perturbation
    y = np.zeros(len(int8_right), dtype=int)
    preds = {("drift", "onnxruntime", "fp32"): [np.where(fp32_right, 0, 1)],
             ("drift", "onnxruntime", "int8-static"): [np.where(int8_right, 0, 1)]}
    rows = evaluate_predictions(preds, y, [Perturbation("clean", "none", 0, lambda x, r: x)])
    return {"schema_version": 1, "preset": "tiny", "weights": "trained", "perturbations": ["clean"],
            "results": rows, "retention": []}


def test_an_int8_model_that_lost_27_points_is_judged_on_the_measurement_not_the_claim():
    fp32 = np.arange(N) < 1890                       # fp32 right on 94.5 %
    int8 = np.arange(N) < 1350                       # int8 right on 67.5 %: 27 points lost
    v = claimed_int8()
    notes = apply_measured([v], robustness_doc(int8, fp32))
    assert v.accuracy_source == MEASURED
    assert v.retention["drop_pts"] == pytest.approx(27.0) and v.accuracy_delta == pytest.approx(-0.27)
    assert v.status == CONTRADICTED and "claims 94.50 %" in v.error and "67.50 %" in v.error
    assert len(notes) == 2            # beyond its 1-point tolerance, and contradicting its claim


def test_a_measured_drop_beyond_the_tolerance_fails_it_even_where_the_claim_is_plausible():
    fp32 = np.arange(N) < 1890
    int8 = np.arange(N) < 1850                       # 2 points lost, accuracy 92.5 %
    v = claimed_int8(accuracy=0.925)                 # a claim within the measured interval
    apply_measured([v], robustness_doc(int8, fp32))
    assert v.status == "failed-tolerance" and "measured in this run" in v.error


def test_a_measurement_that_agrees_keeps_the_variant_and_replaces_the_claim():
    fp32 = np.arange(N) < 1890
    int8 = np.arange(N) < 1887                       # 0.15 points lost
    v = claimed_int8()
    assert apply_measured([v], robustness_doc(int8, fp32)) == []
    assert v.status == "ok" and v.accuracy_source == MEASURED
    assert v.retention["b"] == 3 and v.retention["c"] == 0 and v.retention["verdict"] == "ok"


def test_without_a_measurement_the_claim_stays_and_is_labelled_a_claim():
    v = claimed_int8()
    apply_measured([v], None)
    assert v.accuracy_source == CLAIMED and v.status == "ok" and v.accuracy == 0.945


def test_a_random_init_or_another_preset_is_never_judged_on_these_measurements():
    fp32, int8 = np.arange(N) < 1890, np.arange(N) < 100
    doc = robustness_doc(int8, fp32)
    other = claimed_int8(preset="edge")
    rnd = claimed_int8(weights="random-init")
    apply_measured([other, rnd], doc)
    assert other.status == rnd.status == "ok"


def test_robustness_rows_carry_a_valid_paired_table_and_a_bad_one_is_refused():
    doc = robustness_doc(np.arange(N) < 1850, np.arange(N) < 1890)
    assert validate_robustness(doc) == []
    row = next(r for r in doc["results"] if r["precision"] == "int8-static")
    assert row["paired_fp32"] == {"both_right": 1850, "b": 40, "c": 0, "both_wrong": 110}
    row["paired_fp32"]["b"] = 41
    assert any("adds up to" in e for e in validate_robustness(doc))
    row["paired_fp32"] = {"b": "x"}
    assert any("paired_fp32 must be an object" in e for e in validate_robustness(doc))


def test_a_robustness_file_without_a_clean_perturbation_measures_nothing_here():
    fp32, int8 = np.arange(N) < 1890, np.arange(N) < 100
    doc = robustness_doc(int8, fp32)
    for r in doc["results"]:
        r.update(perturbation="gauss-0.05", kind="noise")
    doc["perturbations"] = ["gauss-0.05"]
    v = claimed_int8()
    assert apply_measured([v], doc) == []
    assert v.status == "ok" and v.accuracy_source == CLAIMED
