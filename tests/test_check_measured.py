"""`drift-edge check` judges an accuracy budget on its own measurement through the deploy session
on the export's held-out samples, never on the number the manifest claims."""
from __future__ import annotations

import copy
import hashlib
import json
import shutil

import numpy as np
import onnx
import pytest
import torch

from cli_run import run
from drift_edge.heldout import measure_retention

PROFILE = """
name = "acc"
preset = "tiny"
threads = [1]
archs = ["raw-only"]
variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]
[[budgets]]
kind = "accuracy"
name = "int8 accuracy"
variant = "onnxruntime:int8-static"
max_drop_pts = 1.0
"""


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A quickly trained raw-only tiny model (easy scenes: 94 % in 10 epochs) exported with
    ONNX Runtime fp32 and static int8."""
    from drift_edge.export import export_arch
    from drift_edge.train import TrainData, recipe_for, train_model
    root = tmp_path_factory.mktemp("measured")
    ck = root / "raw-only.safetensors"
    model, _ = train_model("raw-only", "tiny", recipe=recipe_for("raw-only", "tiny", epochs=10, lr=1e-2),
                           data=TrainData(n_samples=768, n_test=400, difficulty="easy"), out=ck, progress=False)
    export_arch("raw-only", "tiny", root / "exports", checkpoint=ck, formats=("onnx",), quantize="static",
                progress=False, ort_activation="uint8")
    return root, model


def results_doc(export_dir, rec) -> dict:
    """A results file holding the int8 record with the manifest's retention (what bench carries)."""
    from builders import check_doc as doc
    from builders import rounds_record as bench_rec
    d = doc(delta=None)
    d["results"] = [bench_rec("onnxruntime", "int8-static", (1.0, 1.0), arch="raw-only", threads=1,
                              artifact=str(export_dir / rec["path"]), sha256=rec["sha256"], status=rec["status"],
                              retention=rec["retention"])]
    return d


@pytest.mark.slow   # trains and exports a model (the module fixture)
def test_the_measurement_matches_what_the_export_recorded(trained):
    root, _ = trained
    man = json.loads((root / "exports/tiny/raw-only/manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if a["precision"] == "int8-static" and a["runtime"] == "onnxruntime")
    m = measure_retention(root / "exports/tiny/raw-only", "onnxruntime", "int8-static")
    assert (m["n"], m["b"], m["c"]) == (rec["retention"]["n"], rec["retention"]["b"], rec["retention"]["c"])


@pytest.mark.slow
def test_an_int8_file_that_answers_one_class_fails_although_its_manifest_claims_no_drop(trained, tmp_path, capsys):
    from builders import export_onnx, quantize_onnx_static
    root, model = trained
    exports = tmp_path / "exports"
    shutil.copytree(root / "exports", exports)
    d = exports / "tiny" / "raw-only"
    broken = copy.deepcopy(model).eval()
    with torch.no_grad():
        broken.head[-1].bias[1] += 1e4            # always "oil"
    tmp_onnx = export_onnx(broken, tmp_path / "broken.onnx", broken.config.input_shape)
    calib = np.random.default_rng(0).uniform(0.02, 0.6, (8, *broken.config.input_shape[1:])).astype(np.float32)
    tmp_int8 = quantize_onnx_static(tmp_onnx, tmp_path / "broken.int8.onnx", calib)    # an int8 graph (the census)
    onnx.save(onnx.load(str(tmp_int8)), str(d / "model.int8-static.onnx"))    # weights inside the file
    man = json.loads((d / "manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if a["precision"] == "int8-static" and a["runtime"] == "onnxruntime")
    data = (d / rec["path"]).read_bytes()
    rec.update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))   # a consistent, lying manifest
    # that claims no drop at all (set here: what the real int8 file lost is the host's int8 numerics, and
    # on an AVX2 host with 7-bit weights raw-only has lost more than 1 pt)
    r = rec["retention"]
    rec["retention"] = {**r, "both_right": r["both_right"] + r["b"], "b": 0, "c": 0,
                        "both_wrong": r["both_wrong"] + r["c"], "drop_pts": 0.0}
    (d / "manifest.json").write_text(json.dumps(man))
    prof, res, out = tmp_path / "acc.toml", tmp_path / "r.json", tmp_path / "v.json"
    prof.write_text(PROFILE)
    res.write_text(json.dumps(results_doc(d, rec)))
    assert run("check", "--profile", prof, "--results", res, "--exports", exports, "--json", out,
               "--reports", "") == 1
    v = next(x for x in json.loads(out.read_text())["verdicts"] if x["kind"] == "accuracy")
    assert v["verdict"] == "FAIL" and v["source"] == "measured by check" and v["measured"] > 10
    assert v["claimed_drop_pts"] == 0.0 == rec["retention"]["drop_pts"]
    assert "int8 accuracy" in capsys.readouterr().err


@pytest.mark.slow
def test_without_the_export_an_accuracy_budget_is_missing_not_passed(trained, tmp_path, capsys):
    root, _ = trained
    d = root / "exports" / "tiny" / "raw-only"
    man = json.loads((d / "manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if a["precision"] == "int8-static" and a["runtime"] == "onnxruntime")
    prof, res = tmp_path / "acc.toml", tmp_path / "r.json"
    prof.write_text(PROFILE)
    res.write_text(json.dumps(results_doc(d, rec)))
    assert run("check", "--profile", prof, "--results", res, "--exports", tmp_path / "nowhere", "--reports", "") == 2
    assert "not measured by check" in capsys.readouterr().err
