"""The ExecuTorch backend (drift_edge.backends.executorch): a ``.pte`` lowered to XNNPACK is
exported and validated like every artifact, deploys through ``runtime.load``, carries its metadata
inside, is refused when tampered with or outside its folder, builds in int8 through the shared
ladder with a census, and a host without ExecuTorch gets skip records instead of a crash.

ExecuTorch is an optional extra the CI does not install: every test that needs it asks for the
``et`` fixture (``pytest.importorskip("executorch")``); the skip records, the catalog entry and the
latency label are tested everywhere, ExecuTorch or not.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drift_edge import catalog, runtime
from drift_edge.artifacts import IntegrityError
from drift_edge.errors import BadInput

OFF_TARGET = "x86 XNNPACK, not the Arm target"


@pytest.fixture(scope="module")
def et():
    return pytest.importorskip("executorch")


@pytest.fixture(scope="module")
def pte_export(et, tmp_path_factory):
    """Random-init tiny DRIFT, ONNX + fp32 .pte, through the real exporter (read-only for tests)."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("pte-exports")
    export_arch("drift", "tiny", root, random_init=True, formats=("onnx", "executorch"), quantize="none",
                progress=False)
    return root / "tiny" / "drift"


def _record(folder: Path, precision: str = "fp32") -> dict:
    m = json.loads((folder / "manifest.json").read_text())
    return next(a for a in m["artifacts"] if a["runtime"] == "executorch" and a["precision"] == precision)


def _x(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, (n, 6, 32, 32)).astype(np.float32)


def _copy(src: Path, tmp_path: Path) -> Path:
    d = tmp_path / "tiny" / "drift"
    shutil.copytree(src, d)
    return d


# ---------------------------------------------------------------- everywhere
def test_the_catalog_knows_executorch_as_a_built_in_that_runs_no_code():
    i = catalog.info("executorch")
    assert i.builtin and i.format == "executorch" and i.suffixes == (".pte",)
    assert i.artifacts == {"fp32": "model.pte", "int8-static": "model.int8-static.pte"}
    assert i.precisions == ("fp32", "int8-static") and not i.runs_code
    assert catalog.suffix_runtime(".pte")[".pte"] == "executorch"


@pytest.mark.parametrize("runtime_, machine, note", [
    ("executorch", "x86_64", OFF_TARGET), ("executorch", "AMD64", OFF_TARGET), ("executorch", None, OFF_TARGET),
    ("executorch", "aarch64", None), ("executorch", "arm64", None), ("onnxruntime", "x86_64", None)])
def test_an_executorch_latency_off_arm_says_so(runtime_, machine, note):
    assert catalog.latency_note(runtime_, machine) == note


def test_the_report_labels_an_x86_pte_latency_and_never_ranks_it():
    from drift_edge.report.recommendations import candidates_for
    from drift_edge.report.constraints import Constraint
    from drift_edge.report.variants import collect_variants
    results = [{"host": h, "arch": "drift", "preset": "tiny", "runtime": rt, "precision": "int8-static",
                "threads": 1, "batch": 1, "p50_ms": 1.0, "status": "ok"}
               for h in ("x86box", "pi5") for rt in ("executorch", "onnxruntime")]
    merged = {"hosts": {"x86box": {"machine": "x86_64"}, "pi5": {"machine": "aarch64"}}, "results": results}
    vs = {(v.host, v.runtime): v for v in collect_variants(merged, {})}
    assert OFF_TARGET in vs[("x86box", "executorch")].label
    assert OFF_TARGET in vs[("x86box", "executorch")].runtime_label
    assert OFF_TARGET not in vs[("pi5", "executorch")].label and vs[("x86box", "onnxruntime")].latency_note is None
    c = Constraint(profile="p", latency_budget_ms=10.0)
    assert [x.runtime for x in candidates_for(list(vs.values()), "x86box", c)] == ["onnxruntime"]
    assert sorted(x.runtime for x in candidates_for(list(vs.values()), "pi5", c)) == ["executorch", "onnxruntime"]
    from drift_edge.report.tables import ranking_tables
    ranks = {(t.title.split(" on ")[-1], row[2].split(" ")[0]): row[0] for t in ranking_tables(list(vs.values()))
             for row in t.rows}
    assert ranks[("x86box", "ExecuTorch")] == "—" and ranks[("x86box", "ONNX")] == "1"
    assert ranks[("pi5", "ExecuTorch")] in ("1", "2")


def test_a_host_without_executorch_gets_skip_records(monkeypatch, tmp_path):
    """Simulated: the availability checks say no; the fp32 and int8 producers return skip records
    with the reason, which the manifest accepts, and nothing is written."""
    from drift_edge.backends.executorch import availability
    from drift_edge.backends.executorch.export import export_pte
    from drift_edge.models import create_model
    from drift_edge.backends.executorch.int8 import executorch_static_variant
    from drift_edge.records import ArtifactRecord
    why = "the ExecuTorch runtime cannot be used here (ModuleNotFoundError: simulated)"
    for name in ("runtime_available", "export_available", "quantizer_available"):
        monkeypatch.setattr(availability, name, lambda: (False, why))
    import torch
    model = create_model("raw-only", "tiny").eval()
    fp32 = export_pte(model, tmp_path / "model.pte", torch.from_numpy(_x(1)), "{}")
    assert fp32 == {"status": "skipped", "reason": why}
    int8 = executorch_static_variant(model, tmp_path, calib_x=_x(4), eval_x=_x(4, 1), eval_y=np.zeros(4, np.int64),
                                     metadata={}, weights="random-init")
    assert int8["status"] == "skipped" and int8["reason"] == why
    for rec in ({"path": "model.pte", "runtime": "executorch", "precision": "fp32", **fp32}, int8):
        r = ArtifactRecord.from_producer(rec, weights="random-init")
        assert r.status == "skipped" and r.reason == why and not r.has_file
    assert not list(tmp_path.glob("*.pte"))


def test_an_export_on_such_a_host_writes_the_skip_into_its_manifest(monkeypatch, tmp_path):
    from drift_edge.backends.executorch import availability
    from drift_edge.export import export_arch
    monkeypatch.setattr(availability, "export_available", lambda: (False, "simulated: no executorch"))
    export_arch("raw-only", "tiny", tmp_path, random_init=True, formats=("onnx", "executorch"), quantize="none",
                progress=False)
    rec = _record(tmp_path / "tiny" / "raw-only")
    assert rec["status"] == "skipped" and rec["reason"] == "simulated: no executorch" and rec.get("sha256") is None


# ---------------------------------------------------------------- with ExecuTorch
def test_fp32_pte_matches_eager_within_the_onnx_tolerance(pte_export):
    rec, onnx = _record(pte_export), next(a for a in json.loads((pte_export / "manifest.json").read_text())["artifacts"]
                                          if a["runtime"] == "onnxruntime")
    assert rec["status"] == "ok" and rec["path"] == "model.pte" and len(rec["sha256"]) == 64
    assert rec["parity"]["tolerance"] == onnx["parity"]["tolerance"]
    assert rec["parity"]["max_abs"] <= rec["parity"]["tolerance"]["atol"]
    assert rec["parity"]["top1_agreement"] == 1.0 and rec["int8_mac_share"] == 0.0


def test_the_fp32_census_says_what_xnnpack_took(pte_export):
    x = _record(pte_export)["xnnpack"]
    assert x["delegate"] == "XnnpackBackend" and x["delegated_subgraphs"] >= 1
    assert x["delegated_ops"]["aten_convolution_default"] > 0
    assert x["macs_total"] > 0 and x["macs_portable"] == 0 and x["delegated_mac_share"] == 1.0
    # the band-ratio gather (index_select) is what stays on the portable kernels: no multiply-adds
    assert set(x["portable_ops"]) <= {"aten_index_select_default"}


def test_the_metadata_inside_the_pte_is_the_manifests(pte_export):
    from drift_edge.artifacts import read_metadata
    from drift_edge.backends.executorch.session import read_metadata as raw
    meta = read_metadata(pte_export / "model.pte")
    m = json.loads((pte_export / "manifest.json").read_text())
    assert meta["input"]["shape"][1:] == m["input"]["shape"][1:] and meta["class_names"] == m["class_names"]
    assert json.loads(raw(pte_export / "model.pte")) == meta


def test_runtime_load_predicts_with_the_thread_count_asked_for(pte_export):
    ref = runtime.load(pte_export, runtime="onnxruntime").logits(_x(3))
    for threads in (1, 2):
        clf = runtime.load(pte_export, runtime="executorch", threads=threads)
        assert clf.verified and clf.artifact.runtime == "executorch"
        p = clf.predict(_x(3))
        assert p.probabilities.shape == (3, 2) and clf.session.info["threads_in_force"] == threads
        np.testing.assert_allclose(p.logits, ref, atol=1e-4)
    single = runtime.load(pte_export / "model.pte", threads=1).predict(_x(1)[0])
    assert single.labels in (["soil"], ["oil"], "soil", "oil")


def test_a_wrong_input_shape_is_bad_input(pte_export):
    clf = runtime.load(pte_export, runtime="executorch", threads=1)
    with pytest.raises(BadInput):
        clf.predict(np.zeros((1, 6, 16, 16), np.float32))


def test_a_tampered_pte_is_refused(pte_export, tmp_path):
    d = _copy(pte_export, tmp_path)
    data = bytearray((d / "model.pte").read_bytes())
    data[len(data) // 2] ^= 0x01
    (d / "model.pte").write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match="sha256"):
        runtime.load(d, runtime="executorch")
    with pytest.raises(IntegrityError, match="sha256"):
        runtime.load(d / "model.pte")


def test_a_pte_outside_the_folder_is_refused(pte_export, tmp_path):
    d = _copy(pte_export, tmp_path)
    outside = tmp_path / "outside.pte"
    shutil.move(d / "model.pte", outside)
    (d / "model.pte").symlink_to(outside)
    with pytest.raises(BadInput, match="outside|inside"):
        runtime.load(d, runtime="executorch")


def test_a_corrupt_pte_is_bad_input(et, tmp_path):
    (tmp_path / "model.pte").write_bytes(b"not a flatbuffer" * 64)
    with pytest.raises(BadInput, match="ExecuTorch cannot load"):
        runtime.load(tmp_path / "model.pte")


@pytest.mark.parametrize("how", ["tampered", "outside"])
def test_the_bench_refuses_such_a_pte_with_exit_2(pte_export, tmp_path, how):
    d = _copy(pte_export, tmp_path)
    if how == "tampered":
        data = bytearray((d / "model.pte").read_bytes())
        data[100] ^= 0x01
        (d / "model.pte").write_bytes(bytes(data))
    else:
        outside = tmp_path / "evil.pte"
        shutil.move(d / "model.pte", outside)
        (d / "model.pte").symlink_to(outside)
    cp = subprocess.run([sys.executable, "-m", "drift_edge.cli", "bench", "--exports", str(tmp_path), "--preset",
                         "tiny", "--arch", "drift", "--runtime", "executorch", "--threads", "1", "--quick",
                         "--no-progress"], capture_output=True, text=True, timeout=600)
    assert cp.returncode == 2, cp.stderr[-2000:]
    assert "model.pte" in cp.stderr


@pytest.mark.slow
def test_int8_pte_builds_with_its_census_and_metadata(et, tmp_path):
    from drift_edge.artifacts import read_metadata
    from drift_edge.export import export_arch
    export_arch("drift", "tiny", tmp_path, random_init=True, formats=("onnx", "executorch"), quantize="static",
                progress=False, ort_activation="uint8")
    folder = tmp_path / "tiny" / "drift"
    rec = _record(folder, "int8-static")
    assert rec["status"] == "ok" and rec["path"] == "model.int8-static.pte" and len(rec["sha256"]) == 64
    assert rec["int8_mac_share"] >= 0.95 and rec["macs_int8"] > 0
    assert rec["xnnpack"]["delegated_mac_share"] == 1.0 and rec["settings"]["observer"] == "MinMaxObserver"
    assert rec["activation_dtype"].startswith("int8") and rec["weight_dtype"] == "int8 per-channel symmetric"
    assert rec["retention"]["top1_agreement"] >= 0.9 and rec["accuracy"] is None     # random weights
    meta = read_metadata(folder / rec["path"])
    assert meta["precision"] == "int8-static" and meta["quantization"]["runtime"] == "executorch"
    clf = runtime.load(folder, runtime="executorch", precision="int8-static", threads=1)
    assert clf.predict(_x(2)).probabilities.shape == (2, 2)
    # its event trace: every convolution XNNPACK ran is a QC8 (int8) one
    from drift_edge.backends.executorch.profile import profile_artifact
    prof = profile_artifact(clf.artifact, _x(1), threads=1, runs=2)
    convs = [n for n in prof["nodes"] if n["op_type"] == "xnnpack::convolution"]
    assert convs and all(n["precision"] == "int8" and "QC8" in n["kernel"] for n in convs)
    assert prof["runs"] == 2 and len(prof["node_sum_ms"]) == 2 and prof["threads"] == 1


@pytest.mark.slow
def test_a_build_beyond_the_tolerance_climbs_the_shared_ladder(et, tmp_path):
    """A tolerance no build can meet (-1 pt) makes the one ladder (drift_edge.quantize.ladder) climb
    every stage this runtime has; the attempts table and fallback block are every runtime's, the
    smallest drop is published, and no attempt folder is left behind."""
    from drift_edge.models import create_model
    from drift_edge.backends.executorch.int8 import STAGES, executorch_static_variant
    model = create_model("drift", "tiny").eval()
    y = np.arange(16) % 2
    rec = executorch_static_variant(model, tmp_path, calib_x=_x(8), eval_x=_x(16, 1), eval_y=y, metadata={},
                                    weights="trained", tolerance_pts=-1.0)
    assert [a["stage"] for a in rec["attempts"]] == ["default", "calibration", "calibration", "named-scopes"]
    assert rec["fallback"]["stages"] == list(STAGES) and rec["fallback"]["n_attempts"] == 4
    assert "no attempt within the tolerance" in rec["fallback"]["why"]
    named = rec["attempts"][-1]
    assert {"diff", "head"} <= set(named["excluded"]) and named["observer"] and named["lower_s"] > 0
    drops = [a["drop_pts"] for a in rec["attempts"]]
    chosen = next(a for a in rec["attempts"] if a["label"] == rec["fallback"]["chosen"])
    assert chosen["drop_pts"] == min(drops) and rec["status"] in ("failed-tolerance", "inconclusive")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.int8-static.pte"]


def test_the_bench_table_flags_an_off_target_latency_and_says_why():
    """Constructed results: the console table of `drift-edge bench` marks an x86 .pte latency
    OFF-TARGET and says once what that means; a record without the note gets neither."""
    from drift_edge.console import bench_table
    row = {"arch": "drift", "precision": "int8-static", "threads": 1, "p50_ms": 36.5, "status": "ok",
           "weights": "trained"}
    doc = {"host": {"cpu_model": "AMD EPYC"}, "results": [
        {**row, "runtime": "executorch", "latency_note": OFF_TARGET}, {**row, "runtime": "onnxruntime"}]}
    lines = bench_table(doc).splitlines()
    et_row = next(ln for ln in lines if " executorch " in ln)
    ort_row = next(ln for ln in lines if " onnxruntime " in ln)
    assert et_row.rstrip().endswith("OFF-TARGET") and "OFF-TARGET" not in ort_row
    assert [ln for ln in lines if ln.startswith("OFF-TARGET executorch: " + OFF_TARGET)]
    doc["results"] = doc["results"][1:]
    assert "OFF-TARGET" not in bench_table(doc)


@pytest.mark.slow
def test_the_profile_reads_the_pte_event_trace_and_lines_it_up_with_onnx_runtime(pte_export):
    """`drift-edge profile` on a .pte: every XNNPACK operator and portable kernel of the deploy
    session's ETDump, mapped to the model's layers by execution order, every convolution fp32,
    its latency labelled off-target, and ONNX Runtime's fp32 beside it group by group."""
    from drift_edge.profile import run_profile
    doc = run_profile(exports=pte_export.parent.parent, preset="tiny", archs="drift",
                      runtimes="onnxruntime,executorch", precisions="fp32", threads=[1], runs=3, peaks=False,
                      progress=False)
    assert not doc["failed"], doc["failed"]
    p = next(q for q in doc["profiles"] if q["runtime"] == "executorch")
    assert p["tool"].startswith("ExecuTorch ETDump") and p["runs"] == 3 and p["mapped_share"] > 0.95
    assert p["latency_note"] == OFF_TARGET
    convs = [r for r in p["rows"] if r["kind"] == "compute"]
    assert convs and all(r["exec_precision"] == "fp32" and r["macs"] for r in convs)
    assert any(r["kernel_name"].startswith("portable index_select") for r in p["rows"])
    assert {"front-end", "ratio stem", "differential", "head"} <= set(p["groups"])
    (a,) = doc["across"]
    assert set(a["runtimes"]) == {"onnxruntime", "executorch"} and a["latency_notes"] == {"executorch": OFF_TARGET}
