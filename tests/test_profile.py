"""drift-edge profile: nodes mapped to the model's layers, fp32 and int8 lined up per group, the
precision every convolution ran in, SQNR, the census cross-check, and the bad-input rules.
No timing is asserted: the per-layer sums against bench's p50 are what the command reports."""
from __future__ import annotations

import json

import onnx
import pytest

from drift_edge.cli import main
from drift_edge.profile.compare import compare
from drift_edge.profile.layers import UNMAPPED, LayerMap, group_of, layer_of
from drift_edge.profile.run import effective_peaks

from builders import bench_for


@pytest.mark.parametrize("path,layer,group", [
    ("enc_x.stem.0", "raw stem", "raw stem"),
    ("enc_r.stages.1.0.residual.3", "ratio stage 2 block 1", "ratio stage 2"),
    ("enc_x.stages.3.1.shortcut.0", "raw stage 4 block 2", "raw stage 4"),
    ("ratios", "front-end ratios", "front-end"),
    ("norm_raw", "front-end norm_raw", "front-end"),
    ("diff", "differential", "differential"),
    ("head.0", "head", "head"),
    ("", UNMAPPED, UNMAPPED),
])
def test_layer_and_group_of_module_paths(path, layer, group):
    assert layer_of(path) == layer
    assert group_of(layer) == group


def _fp32_graph(tiny_exports):
    return onnx.load(str(tiny_exports / "tiny" / "drift" / "model.onnx"))


def test_layer_map_resolves_runtime_renamings(tiny_exports):
    g = _fp32_graph(tiny_exports)
    lm = LayerMap.from_onnx(g)
    conv = next(n for n in g.graph.node if n.op_type == "Conv")
    path = lm.nodes[conv.name]
    assert path.startswith(("enc_x", "enc_r"))
    # ONNX Runtime: quantised node names carry _token_N, NCHWc nodes are named after their output
    assert lm.resolve(f"{conv.name}_token_12") == path
    assert lm.resolve(f"{conv.output[0]}_nchwc") == path
    # OpenVINO: a fused or decomposed node keeps the IR name before '/', or lists what it fused
    assert lm.resolve(f"{conv.name}/WithoutBiases/DequantizationMultiply") == path
    assert lm.resolve("Reorder_17", names=("nothing", conv.name)) == path
    assert lm.resolve("Constant_99") == ""
    assert lm.macs_of(f"{conv.name}_token_3") == lm.compute[conv.name]["macs"] > 0
    layers = lm.layer_macs()
    assert sum(layers.values()) == sum(c["macs"] for c in lm.compute.values())
    assert any(k.startswith("ratio stem") for k in layers)


def _group(name, ms, macs=0, compute_ms=0.0, precisions=None, float_compute=(), reorder_ms=0.0, qdq_ms=0.0):
    return name, {"ms": ms, "compute_ms": compute_ms, "reorder_ms": reorder_ms, "qdq_ms": qdq_ms, "macs": macs,
                  "precisions": precisions or {}, "kernels": {}, "float_compute": list(float_compute), "fused": 0,
                  "nodes": 1}


def _prof(precision, groups, p50):
    return {"arch": "drift", "runtime": "onnxruntime", "precision": precision, "threads": 1, "bench_p50_ms": p50,
            "groups": dict(groups)}


def test_compare_ranks_the_groups_above_the_peak_scaled_time():
    f = _prof("fp32", [_group("ratio stem", 20.0, 10**9, 20.0, {"fp32": 1}),
                       _group("raw stage 1", 10.0, 10**9, 10.0, {"fp32": 4}),
                       _group("front-end", 1.0)], 31.0)
    i = _prof("int8-static", [_group("ratio stem", 12.0, 10**9, 12.0, {"int8": 1}),
                              _group("raw stage 1", 4.0, 10**9, 3.0, {"int8": 3, "fp32": 1}, ["enc_x.stages.0.0"],
                                     qdq_ms=1.0),
                              _group("front-end", 2.0, reorder_ms=0.5)], 18.0)
    c = compare(f, i, {"fp32": {"gflops_per_s": 100.0}, "int8": {"gflops_per_s": 200.0}})
    assert c["peak_allowed_speedup"] == pytest.approx(2.0)
    assert c["speedup"] == pytest.approx(31.0 / 18.0)
    by = {g["group"]: g for g in c["groups"]}
    assert by["ratio stem"]["excess_ms"] == pytest.approx(12.0 - 10.0)
    assert by["front-end"]["excess_ms"] == pytest.approx(2.0 - 0.5)
    assert by["raw stage 1"]["excess_ms"] == pytest.approx(4.0 - 5.0)     # under its floor: not in the gap
    assert [g["group"] for g in c["gap_groups"]] == ["ratio stem", "front-end"]
    assert c["gap_groups"][0]["share_of_gap"] == pytest.approx(2.0 / 3.5)
    assert "float island x1" in by["raw stage 1"]["flags"] and "Q/DQ" in by["raw stage 1"]["flags"]
    assert "reorders" in by["front-end"]["flags"]
    assert c["float_layers"] == [{"group": "raw stage 1", "layers": ["enc_x.stages.0.0"], "int8_ms": 4.0}]


def test_effective_peak_is_the_best_rate_reached_in_the_run():
    gemm = {"fp32": {"gflops_per_s": 50.0, "kernel": "torch.mm"}, "int8": {"gflops_per_s": 60.0, "kernel": "x"}}
    p = {"runtime": "openvino", "precision": "int8-static",
         "groups": dict([_group("raw stage 2", 2.0, 10**8, 2.0, {"int8": 5}),          # 100 GFLOP/s
                         _group("head", 0.1, 10**8, 0.1, {"int8": 1}),                 # too short to count
                         _group("raw stage 1", 2.0, 10**9, 2.0, {"int8": 3, "fp32": 1})])}  # mixed: not a peak
    out = effective_peaks(gemm, [p])
    assert out["int8"]["gflops_per_s"] == pytest.approx(100.0)
    assert "raw stage 2" in out["int8"]["source"]
    assert out["fp32"]["gflops_per_s"] == 50.0 and "GEMM" in out["fp32"]["source"]
    assert effective_peaks(None, [p]) is None


@pytest.fixture(scope="module")
def profiled(tiny_exports, tmp_path_factory):
    out = tmp_path_factory.mktemp("profile") / "profile.json"
    code = main(["profile", "--exports", str(tiny_exports), "--preset", "tiny", "--arch", "drift",
                 "--runtime", "onnxruntime,openvino,torchscript", "--runs", "3", "--no-peaks", "--no-progress",
                 "--reports", "", "--json", str(out)])
    assert code == 0
    return json.loads(out.read_text())


@pytest.mark.isa_sensitive
@pytest.mark.slow
def test_profile_maps_every_node_and_every_convolution_has_a_precision(profiled):
    doc = profiled
    assert doc["kind"] == "drift-edge-profile" and doc["schema_version"] == 1
    keys = {(p["runtime"], p["precision"]) for p in doc["profiles"]}
    assert keys == {(rt, pr) for rt in ("onnxruntime", "openvino", "torchscript") for pr in ("fp32", "int8-static")}
    for p in doc["profiles"]:
        assert p["mapped_share"] > 0.95, (p["runtime"], p["precision"])
        assert p["bench_p50_ms"] > 0 and p["node_sum_p50_ms"] > 0 and p["runs"] == 3
        convs = [r for r in p["rows"] if r["kind"] == "compute"]
        assert convs and all(r["exec_precision"] in ("int8", "fp32") for r in convs)
        if p["runtime"] == "onnxruntime":      # NCHWc convs named after the tensor they (or their ReLU) write
            assert all(r["macs"] for r in convs), [r["name"] for r in convs if not r["macs"]]
        if p["precision"] == "fp32":
            assert all(r["exec_precision"] == "fp32" for r in convs)
        else:
            assert p["census_check"]["agree"], p["census_check"]
        assert {"ratio stem", "differential", "head", "front-end"} <= set(p["groups"])


@pytest.mark.isa_sensitive
@pytest.mark.slow
def test_profile_lines_fp32_and_int8_up_with_sqnr_and_skips_what_it_cannot(profiled):
    doc = profiled
    comps = {c["runtime"]: c for c in doc["comparisons"]}
    assert set(comps) == {"onnxruntime", "openvino", "torchscript"}
    ort = comps["onnxruntime"]
    assert ort["peak_allowed_speedup"] is None           # --no-peaks: no peak claim made
    # the int8 error of each layer group, on calibration samples (ONNX Runtime; OpenVINO says why not)
    assert sum(g["sqnr_db"] is not None for g in ort["groups"]) >= 5
    s = doc["sqnr"]["drift/onnxruntime"]
    assert s["n_samples"] == 16 and s["n_matched"] > 10 and "error" not in s
    assert all(v["sqnr_db"] > 0 for v in s["layers"].values())
    assert all(g["sqnr_db"] is None for g in comps["openvino"]["groups"])
    assert "low-precision transformations" in doc["sqnr"]["drift/openvino"]["error"]
    # the same model on the three runtimes, group by group, against the fastest by bench p50
    assert {(a["precision"], len(a["runtimes"])) for a in doc["across"]} == {("fp32", 3), ("int8-static", 3)}
    for a in doc["across"]:
        assert a["fastest"] == a["runtimes"][0] and len(a["slower"]) == 2
        assert {"ratio stem", "head"} <= {g["group"] for g in a["groups"]}


def test_a_runtime_without_a_profiler_is_a_skip_record(tiny_exports, monkeypatch):
    from drift_edge.profile import run as prun
    monkeypatch.setattr(prun, "PROFILED", ("openvino",))
    doc = prun.run_profile(exports=tiny_exports, preset="tiny", archs="raw-only", runtimes="onnxruntime",
                           precisions="fp32", threads=[1], runs=1, peaks=False, sqnr=False, progress=False)
    assert doc["profiles"] == [] and doc["comparisons"] == []
    assert [(s["runtime"], s["status"]) for s in doc["skipped"]] == [("onnxruntime", "skipped")]
    assert "no per-layer profiler for onnxruntime" in doc["skipped"][0]["reason"]


@pytest.mark.parametrize("args,needle", [
    (["--runs", "0"], "--runs"),
    (["--threads", "0"], "--threads"),
    (["--arch", "nope"], "nope"),
    (["--runtime", "tensorrt"], "tensorrt"),
    (["--precision", "int4"], "int4"),
])
def test_profile_bad_flags_exit_2_and_write_nothing(tiny_exports, tmp_path, capsys, args, needle):
    out = tmp_path / "p.json"
    code = main(["profile", "--exports", str(tiny_exports), "--preset", "tiny", "--no-progress",
                 "--reports", str(tmp_path / "rep"), "--json", str(out), *args])
    assert code == 2
    assert needle in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "rep").exists()


def test_profile_without_exports_exits_2(tmp_path, capsys):
    assert main(["profile", "--exports", str(tmp_path / "none"), "--preset", "tiny", "--no-progress",
                 "--reports", ""]) == 2
    assert "error" in capsys.readouterr().err




@pytest.mark.slow
def test_report_explains_why_int8_buys_what_it_buys(profiled, tiny_exports, tmp_path):
    from drift_edge.report import build_report
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    prof = tmp_path / "profile.json"
    prof.write_text(json.dumps(profiled))
    d = build_report([bench], tiny_exports, tmp_path / "reports", "why", profile_results=prof)
    md = (d / "report.md").read_text()
    assert "## Why int8 buys " in md
    for rt in ("onnxruntime", "openvino", "torchscript"):
        assert f"**drift, {rt}: fp32 vs int8-static at 1 thread(s)**" in md
    assert "| ratio stem |" in md and "Most int8 time:" in md
    assert (d / "profile-layer-groups.png").stat().st_size > 0
    merged = json.loads((d / "results.json").read_text())
    assert "profile-layer-groups.png" in merged["report"]["plots"]
    assert {c["runtime"] for c in merged["why_int8"]["comparisons"]} == {"onnxruntime", "openvino", "torchscript"}


@pytest.mark.parametrize("change,needle", [
    (lambda d: d.update(kind="bench"), "not a drift-edge profile"),
    (lambda d: d.update(schema_version=99), "schema_version"),
    (lambda d: d["comparisons"][0].pop("groups"), "comparisons[0].groups"),
    (lambda d: d["profiles"][0].update(threads="one"), "profiles[0].threads"),
    (lambda d: d["across"][0].pop("slower"), "across[0].slower"),
])
def test_report_refuses_a_malformed_profile_and_writes_nothing(profiled, tiny_exports, tmp_path, change, needle):
    import copy

    from drift_edge.errors import BadInput
    from drift_edge.report import build_report
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    doc = copy.deepcopy(profiled)
    change(doc)
    prof = tmp_path / "profile.json"
    prof.write_text(json.dumps(doc))
    with pytest.raises(BadInput, match=needle.replace("[", r"\[").replace("]", r"\]")):
        build_report([bench], tiny_exports, tmp_path / "reports", "why", profile_results=prof)
    assert not (tmp_path / "reports").exists()


def test_torch_ops_in_execution_order_map_to_the_eager_modules():
    from drift_edge.profile.layers import order_paths
    ops = ["aten::sub", "aten::quantize_per_tensor", "quantized::conv2d_relu", "quantized::conv2d",
           "quantized::add_relu", "aten::dequantize", "aten::index_select", "aten::div", "aten::quantize_per_tensor",
           "quantized::conv2d_relu", "quantized::add_relu", "aten::dequantize", "aten::sub", "aten::abs",
           "quantized::conv2d_relu", "aten::adaptive_avg_pool2d", "aten::flatten", "aten::cat", "aten::linear"]
    compute = ["enc_x.stem.0", "enc_x.stages.0.0.residual.0", "enc_r.stem.0", "diff.conv", "head.0"]
    got = order_paths(ops, compute)
    assert got == ["norm_raw", "norm_raw", "enc_x.stem.0", "enc_x.stages.0.0.residual.0",
                   "enc_x.stages.0.0.residual.0", "enc_x.stages.0.0.residual.0",      # the block's add, dequantise
                   "ratios", "ratios", "ratios", "enc_r.stem.0",
                   "enc_r.stem.0", "enc_r.stem.0", "diff.conv", "diff.conv", "diff.conv",  # |F_X - F_R|
                   "pool", "pool", "head.0", "head.0"]
