"""Robustness of deployed variants: every artifact (fp32 + int8, both runtimes) under the
perturbation suite, the same perturbed inputs for all, int8 retention against fp32."""
import json
import shutil

import numpy as np
import pytest

from drift_edge import runtime
from drift_edge.cli import main
from drift_edge.errors import BadInput
from drift_edge.metrics import accuracy
from drift_edge.models.config import ModelConfig
from drift_edge.perturb import standard_suite
from drift_edge.robustness import (evaluate_predictions, find_variants, markdown, perturb_all,
                                   random_init_warning, retention_summary)

N_SAMPLES = 160   # synthetic dataset size before the split, for the quick training run
N_EVAL = 32       # robustness --n-samples: an evenly spread subset of the preset's test split


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A quickly trained raw-only tiny model (so predictions depend on the input), exported with
    dynamic and static int8 for TorchScript and ONNX Runtime, then the robustness command."""
    from drift_edge.export import export_arch
    from drift_edge.train import TrainData, recipe_for, train_model

    root = tmp_path_factory.mktemp("rob")
    ck = root / "raw-only.safetensors"
    train_model("raw-only", "tiny", recipe=recipe_for("raw-only", "tiny", epochs=3, lr=3e-3),
                data=TrainData(n_samples=N_SAMPLES), out=ck, progress=False)
    exports = root / "exports"
    export_arch("raw-only", "tiny", exports, checkpoint=ck, progress=False)
    out = root / "rob.json"
    rc = main(["robustness", "--preset", "tiny", "--exports", str(exports), "--arch", "raw-only",
               "--n-samples", str(N_EVAL), "--json", str(out), "--plot", str(root / "rob.png")])
    assert rc == 0
    return {"root": root, "exports": exports, "report": json.loads(out.read_text()), "json": out}


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_report_schema_and_int8_rows(exported):
    rep = exported["report"]
    assert rep["schema_version"] == 1 and rep["preset"] == "tiny" and rep["data"] == "synthetic"
    assert rep["weights"] == "trained"
    names = [p.name for p in standard_suite(["blue", "green", "red", "red_edge", "nir", "panchromatic"])]
    assert rep["perturbations"] == names
    man = json.loads((exported["exports"] / "tiny/raw-only/manifest.json").read_text())
    runnable = {(a["runtime"], a["precision"]) for a in man["artifacts"] if a["status"] not in ("failed", "skipped")}
    got = {(r["runtime"], r["precision"]) for r in rep["results"]}
    assert got == runnable
    # a variant this host cannot run (OpenVINO bf16 without AVX512-BF16/AMX) is listed with its reason
    not_run = {(a["runtime"], a["precision"]): a["reason"] for a in man["artifacts"] if a["status"] == "skipped"}
    assert {(s["runtime"], s["precision"]): s["reason"] for s in rep["skipped"]} == not_run
    for rt in ("torchscript", "onnxruntime"):
        for prec in ("int8-dynamic", "int8-static"):
            rows = [r for r in rep["results"] if (r["runtime"], r["precision"]) == (rt, prec)]
            assert [r["perturbation"] for r in rows] == names, (rt, prec)
            assert all(set(r) >= {"arch", "runtime", "precision", "perturbation", "kind", "value", "accuracy",
                                  "top1_agreement_fp32", "n_samples"} for r in rows)
            assert all(0.0 <= r["top1_agreement_fp32"] <= 1.0 for r in rows)
    assert {(r["runtime"], r["precision"]) for r in rep["retention"]} == {
        (rt, p) for rt, p in runnable if p != "fp32"}
    for r in rep["retention"]:
        assert set(r) >= {"arch", "runtime", "precision", "mean_accuracy_ratio", "min_accuracy_ratio",
                          "worst_perturbation"}
    assert exported["json"].with_suffix(".md").is_file()
    assert (exported["root"] / "rob.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_accuracy_and_agreement_come_from_the_artifacts_predictions(exported):
    """Recompute, independently of the command, accuracy and fp32 agreement of the int8-static
    ONNX variant under a few perturbations from the artifact's own predictions."""
    from drift_edge.data import load_split

    rep = exported["report"]
    d = exported["exports"] / "tiny/raw-only"
    man = json.loads((d / "manifest.json").read_text())
    x, y, _ = load_split("synthetic", ModelConfig.from_dict(man["config"]), "test")
    pick = np.unique(np.linspace(0, len(y) - 1, N_EVAL).round().astype(int))
    x, y = x[pick], y[pick]
    assert len(y) == N_EVAL
    suite = standard_suite(man["input"]["band_names"])
    xs = perturb_all(x, suite, 42)
    fp32 = runtime.load(d / "model.onnx")
    q8 = runtime.load(d / "model.int8-static.onnx")
    cell = {(r["runtime"], r["precision"], r["perturbation"]): r for r in rep["results"]}
    fp32_accs = []
    for i, p in enumerate(suite):
        ref, pred = fp32.logits(xs[i]).argmax(1), q8.logits(xs[i]).argmax(1)
        r = cell[("onnxruntime", "int8-static", p.name)]
        assert r["accuracy"] == pytest.approx(accuracy(y, pred)), p.name
        assert r["top1_agreement_fp32"] == pytest.approx(float((pred == ref).mean())), p.name
        assert r["n_samples"] == len(y)
        fp32_accs.append(cell[("onnxruntime", "fp32", p.name)]["accuracy"])
        assert fp32_accs[-1] == pytest.approx(accuracy(y, ref))
    assert len(set(fp32_accs)) > 1          # the perturbations do move accuracy
    # retention of that variant from the same numbers
    ratios = {p.name: cell[("onnxruntime", "int8-static", p.name)]["accuracy"] / a
              for p, a in zip(suite, fp32_accs) if a > 0}
    ret = next(r for r in rep["retention"] if (r["runtime"], r["precision"]) == ("onnxruntime", "int8-static"))
    assert ret["mean_accuracy_ratio"] == pytest.approx(np.mean(list(ratios.values())))
    assert ret["min_accuracy_ratio"] == pytest.approx(min(ratios.values()))
    assert ratios[ret["worst_perturbation"]] == pytest.approx(min(ratios.values()))


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_same_perturbed_inputs_for_every_variant(exported):
    x = np.random.default_rng(0).uniform(0.05, 0.8, (8, 6, 16, 16)).astype(np.float32)
    suite = standard_suite(["b1", "b2", "b3", "b4", "b5", "b6"])
    a, b = perturb_all(x, suite, 42), perturb_all(x, suite, 42)
    assert all(np.array_equal(u, v) for u, v in zip(a, b))
    c = perturb_all(x, suite, 43)
    noisy = [i for i, p in enumerate(suite) if p.kind == "noise"]
    assert all(not np.array_equal(a[i], c[i]) for i in noisy)
    shas = [p["sha256"] for p in exported["report"]["perturbation_inputs"]]
    assert len(shas) == len(exported["report"]["perturbations"]) and len(set(shas)) == len(shas)


def test_retention_and_agreement_arithmetic():
    suite = standard_suite(["a", "b"])[:3]      # clean, gain x0.25, gain x0.5
    y = np.array([0, 0, 1, 1])
    preds = {("m", "onnxruntime", "fp32"): [np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1]), np.array([1, 1, 1, 1])],
             ("m", "onnxruntime", "int8-static"): [np.array([0, 0, 1, 0]), np.array([0, 1, 1, 1]),
                                                   np.array([0, 0, 0, 0])],
             ("m", "torchscript", "int8-dynamic"): [np.array([0, 0, 1, 1])] * 3}
    rows = evaluate_predictions(preds, y, suite)
    cell = {(r["runtime"], r["precision"], r["perturbation"]): r for r in rows}
    assert cell[("onnxruntime", "int8-static", "clean")]["accuracy"] == 0.75
    assert cell[("onnxruntime", "int8-static", "clean")]["top1_agreement_fp32"] == 0.75
    assert cell[("onnxruntime", "int8-static", "gain x0.5")]["top1_agreement_fp32"] == 0.0
    assert cell[("onnxruntime", "fp32", "clean")]["top1_agreement_fp32"] == 1.0
    assert cell[("torchscript", "int8-dynamic", "clean")]["top1_agreement_fp32"] is None
    ret = {(r["runtime"], r["precision"]): r for r in retention_summary(rows)}
    r = ret[("onnxruntime", "int8-static")]
    # ratios: 0.75/1.0, 0.75/0.75, 0.5/0.5
    assert r["mean_accuracy_ratio"] == pytest.approx((0.75 + 1 + 1) / 3)
    assert r["min_accuracy_ratio"] == pytest.approx(0.75) and r["worst_perturbation"] == "clean"
    assert r["min_top1_agreement_fp32"] == 0.0
    assert ret[("torchscript", "int8-dynamic")]["mean_accuracy_ratio"] is None
    assert "no fp32 torchscript" in ret[("torchscript", "int8-dynamic")]["note"]


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_random_init_is_said_loudly(exported):
    rep = dict(exported["report"], weights="random-init", weights_by_arch={"raw-only": "random-init"})
    warn = random_init_warning(rep)
    assert warn and "NOT meaningful" in warn
    assert "NOT meaningful" in markdown(rep)
    assert random_init_warning(exported["report"]) is None


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_failed_artifacts_are_skipped_and_a_missing_listed_file_is_refused(exported, tmp_path):
    src = exported["exports"] / "tiny/raw-only"
    dst = tmp_path / "exports/tiny/raw-only"
    shutil.copytree(src, dst)
    man = json.loads((dst / "manifest.json").read_text())
    man["artifacts"].append({"path": "model.int8-x.onnx", "runtime": "onnxruntime", "precision": "bf16",
                             "status": "failed", "error": "boom"})
    (dst / "manifest.json").write_text(json.dumps(man))
    variants, skipped = find_variants(tmp_path / "exports", "tiny")
    assert ("onnxruntime", "bf16") not in {(v.runtime, v.precision) for v in variants}
    reasons = {(s["runtime"], s["precision"]): s["reason"] for s in skipped}
    assert reasons[("onnxruntime", "bf16")] == "boom"
    (dst / "model.int8-dynamic.ts").unlink()     # listed as written, now gone: refused, not skipped
    with pytest.raises(BadInput, match="does not exist"):
        find_variants(tmp_path / "exports", "tiny")
    with pytest.raises(BadInput):
        find_variants(tmp_path / "nowhere", "tiny")
    assert main(["robustness", "--exports", str(tmp_path / "nowhere"), "--json", str(tmp_path / "r.json")]) == 2


@pytest.mark.slow   # trains and exports a model first (the module fixture)
def test_report_section_carries_the_measured_robustness(exported):
    from drift_edge.report.studies import load_robustness, robustness_section

    rep = exported["report"]
    assert load_robustness(exported["json"], ["edge"]) is None          # other preset: left out
    doc = load_robustness(exported["json"], ["tiny"])
    sec = robustness_section(doc, str(exported["json"]))
    acc_table, ret_table = sec.tables[0], sec.tables[-1]
    assert "onnxruntime int8-static" in acc_table.columns
    col = acc_table.columns.index("onnxruntime int8-static")
    cell = {(r["runtime"], r["precision"], r["perturbation"]): r for r in rep["results"]}
    for row in acc_table.rows:
        assert row[col] == f"{cell[('onnxruntime', 'int8-static', row[0])]['accuracy'] * 100:.1f}"
    assert {(r[1], r[2]) for r in ret_table.rows} >= {("onnxruntime", "int8-static"), ("torchscript", "int8-dynamic")}
