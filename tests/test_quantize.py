"""Int8 quantisation: op census, int8 MAC share, retention from predictions, fallback.

The models here are tiny and randomly initialised; labels are the fp32 model's own argmax on
random reflectance-like inputs, so fp32 accuracy is 1.0 and any int8 error shows up as a drop.
Real retention figures come from trained checkpoints through ``drift-edge export``.
"""
from __future__ import annotations

import copy
import json

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper

from drift_edge.fileio import sha256_file
from drift_edge.hostinfo import int8_saturates
from drift_edge.retention import retention
from drift_edge.models import create_model, list_models
from drift_edge.backends.onnxruntime.variants import quantize_variants
from drift_edge.quantize import SENSITIVE_SCOPES
from drift_edge.backends.calibration import select_calibration
from drift_edge.backends.onnx_graph import nodes_in_scopes, onnx_census, qdq_unwrapped_convs
from drift_edge.backends.torch_macs import float_module_macs
from drift_edge.backends.onnxruntime.quantize import NumpyCalibrationReader, preprocess, quantize_onnx_static, run_onnx
from drift_edge.backends.torchscript.quantize import run_torch
from drift_edge.quantize.settings import QuantSettings
from drift_edge.batching import run_batched
from drift_edge.backends.torchscript.session import file_session as torchscript_file_session

from builders import assert_op_counts, by_name, export_onnx, make_data

ARCHS = list_models()
#: the single-stream and the two-stream + differential architectures in the fast set; the other
#: two (the same building blocks) in the slow one
ARCH_PARAMS = [pytest.param(a, marks=() if a in ("raw-only", "drift") else pytest.mark.slow) for a in ARCHS]

FILES = {"model.int8-dynamic.ts", "model.int8-dynamic.onnx", "model.int8-static.ts", "model.int8-static.onnx"}








@pytest.fixture(scope="module")
def quantised(tmp_path_factory):
    """Per architecture: tiny model, its fp32 ONNX and all four variants (no fallback)."""
    cache = {}

    def get(arch):
        if arch not in cache:
            torch.manual_seed(0)
            model = create_model(arch, "tiny").eval()
            d = tmp_path_factory.mktemp(arch)
            calib_x, eval_x, eval_y = make_data(model)
            assert 0 < eval_y.mean() < 1
            onnx_path = export_onnx(model, d / "model.onnx", model.config.input_shape)
            recs = quantize_variants(model, onnx_path, d, calib_x=calib_x, eval_x=eval_x, eval_y=eval_y,
                                     metadata={"arch": arch, "preset": "tiny"}, tolerance_pts=100.0)
            cache[arch] = dict(model=model, dir=d, onnx=onnx_path, recs=by_name(recs), eval_x=eval_x,
                               eval_y=eval_y, calib_x=calib_x)
        return cache[arch]
    return get


# --------------------------------------------------------------------------- hand-built graph
def _two_node_model(qdq_conv: bool, integer_conv: bool = False):
    """Conv 3->4, 3x3, pad 1 on [N,3,8,8] (MACs 4*8*8*27 = 6912), Flatten, Gemm 256->10 (2560)."""
    rng = np.random.default_rng(0)
    w = numpy_helper.from_array(rng.standard_normal((4, 3, 3, 3)).astype(np.float32), "conv.weight")
    gw = numpy_helper.from_array(rng.standard_normal((10, 256)).astype(np.float32), "head.weight")
    inits, nodes = [w, gw], []
    x_in, w_in = "x", "conv.weight"
    if integer_conv:
        wq = numpy_helper.from_array(rng.integers(-8, 8, (4, 3, 3, 3)).astype(np.int8), "conv.weight_quantized")
        inits = [wq, gw]
        nodes.append(helper.make_node("DynamicQuantizeLinear", ["x"], ["xq", "xs", "xz"], name="dql"))
        nodes.append(helper.make_node("ConvInteger", ["xq", "conv.weight_quantized", "xz"], ["yi"], name="conv",
                                      pads=[1, 1, 1, 1]))
        nodes.append(helper.make_node("Cast", ["yi"], ["y"], to=TensorProto.FLOAT, name="cast"))
    else:
        if qdq_conv:
            inits += [numpy_helper.from_array(np.array(0.05, np.float32), "s"),
                      numpy_helper.from_array(np.array(0, np.int8), "z")]
            nodes += [helper.make_node("QuantizeLinear", ["x", "s", "z"], ["xq"], name="q_x"),
                      helper.make_node("DequantizeLinear", ["xq", "s", "z"], ["xdq"], name="dq_x"),
                      helper.make_node("QuantizeLinear", ["conv.weight", "s", "z"], ["wq"], name="q_w"),
                      helper.make_node("DequantizeLinear", ["wq", "s", "z"], ["wdq"], name="dq_w")]
            x_in, w_in = "xdq", "wdq"
        nodes.append(helper.make_node("Conv", [x_in, w_in], ["y"], name="conv", pads=[1, 1, 1, 1]))
    nodes += [helper.make_node("Flatten", ["y"], ["f"], name="flat"),
              helper.make_node("Gemm", ["f", "head.weight"], ["logits"], name="gemm", transB=1)]
    graph = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, 8, 8])],
                              [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["N", 10])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])


@pytest.mark.parametrize("kind", ["qdq", "integer", "float"])
def test_mac_share_of_hand_built_graph(kind):
    m = _two_node_model(qdq_conv=kind == "qdq", integer_conv=kind == "integer")
    onnx.checker.check_model(m)
    c = onnx_census(m)
    assert c["macs_total"] == 6912 + 2560
    assert c["unknown_mac_nodes"] == []
    if kind == "float":
        assert c["int8_mac_share"] == 0.0 and c["float_islands"] == ["conv", "gemm"]
    else:
        assert c["int8_mac_share"] == pytest.approx(6912 / 9472)
        assert c["float_islands"] == ["gemm"]
    assert c["op_census"]["Gemm"] == 1
    assert qdq_unwrapped_convs(m) == (["gemm"] if kind == "qdq" else
                                      ["gemm"] if kind == "integer" else ["conv", "gemm"])


# --------------------------------------------------------------------------- all architectures


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_every_variant_is_written_recorded_and_no_temp_file_is_left(quantised, arch_name):
    q = quantised(arch_name)
    recs, d = q["recs"], q["dir"]
    assert set(recs) == FILES
    assert {p.name for p in d.iterdir()} - {"model.onnx.data"} == FILES | {"model.onnx"}
    for path, r in recs.items():
        assert r["status"] == "ok", r
        assert r["sha256"] == sha256_file(d / path) and r["bytes"] == (d / path).stat().st_size
        assert r["reduce_range"] == int8_saturates()
        assert set(r["host_isa"]) >= {"avx2", "avx512_vnni", "amx"}


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_torch_hooks_and_onnx_shapes_count_the_same_macs(quantised, arch_name):
    q = quantised(arch_name)
    total = onnx_census(q["onnx"])["macs_total"]
    assert {p: r["macs_total"] for p, r in q["recs"].items()} == {p: total for p in FILES}


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_onnx_dynamic_graph_uses_convinteger_for_every_conv(quantised, arch_name):
    q = quantised(arch_name)
    n_conv = onnx_census(q["onnx"])["op_census"]["Conv"]
    census = q["recs"]["model.int8-dynamic.onnx"]["op_census"]
    assert_op_counts(census, ConvInteger=n_conv, Conv=0)
    assert census["DynamicQuantizeLinear"] > 0


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_onnx_static_graph_wraps_every_conv_in_qdq(quantised, arch_name):
    q = quantised(arch_name)
    n_conv = onnx_census(q["onnx"])["op_census"]["Conv"]
    sta = q["recs"]["model.int8-static.onnx"]
    assert_op_counts(sta["op_census"], ConvInteger=0, DynamicQuantizeLinear=0, Conv=n_conv)
    assert qdq_unwrapped_convs(onnx.load(str(q["dir"] / "model.int8-static.onnx"))) == []
    assert sta["int8_mac_share"] > 0.9 and sta["float_islands"] == []
    assert sta["calibration"] == "minmax" and sta["n_calib"] == len(q["calib_x"])


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_torchscript_static_runs_the_convolutions_in_int8(quantised, arch_name):
    assert quantised(arch_name)["recs"]["model.int8-static.ts"]["int8_mac_share"] > 0.9


@pytest.mark.parametrize("arch_name", ARCH_PARAMS)
def test_torch_dynamic_quantises_exactly_the_head(quantised, arch_name):
    q = quantised(arch_name)
    head = [m for n, m in q["model"].named_modules() if n.startswith("head.") and isinstance(m, torch.nn.Linear)]
    head_macs = sum(m.in_features * m.out_features for m in head)
    tdyn = q["recs"]["model.int8-dynamic.ts"]
    assert tdyn["macs_int8"] == head_macs
    assert tdyn["int8_mac_share"] == pytest.approx(head_macs / onnx_census(q["onnx"])["macs_total"])
    assert tdyn["int8_mac_share"] < 0.01
    assert tdyn["op_census"]["quantized.dynamic.Linear"] == 2 and "Conv2d" in tdyn["op_census"]
    assert all(not f.startswith("head.") for f in tdyn["float_islands"])


@pytest.mark.parametrize("arch_name", ["drift", "raw-only"])
def test_artifacts_reload_run_and_carry_metadata(quantised, arch_name):
    q = quantised(arch_name)
    d, recs = q["dir"], q["recs"]
    x_new = np.random.default_rng(5).uniform(0.02, 0.6, (3, *q["model"].config.input_shape[1:])).astype(np.float32)
    for path in ("model.int8-static.ts", "model.int8-dynamic.ts"):
        ts = torchscript_file_session(d / path)
        meta = json.loads(ts.info["embedded_metadata"])
        assert meta["arch"] == arch_name and meta["precision"] == recs[path]["precision"]
        assert meta["host_isa"] == recs[path]["host_isa"]
        for n in (1, 3):
            out = ts.run(x_new[:n])
            assert out.shape == (n, q["model"].config.num_classes) and np.isfinite(out).all()
        # the recorded figures are those of this very file's predictions
        again = retention(run_torch(q["model"], q["eval_x"]), run_batched(ts.run, q["eval_x"]), q["eval_y"], 2)
        for k in ("accuracy", "f1", "top1_agreement"):
            assert recs[path][k] == pytest.approx(again[k])
    for path in ("model.int8-static.onnx", "model.int8-dynamic.onnx"):
        m = onnx.load(str(d / path))
        meta = json.loads({p.key: p.value for p in m.metadata_props}["drift_edge"])
        assert meta["precision"] == recs[path]["precision"] and meta["quantization"]["runtime"] == "onnxruntime"
        assert run_onnx(d / path, x_new).shape == (3, 2)


# --------------------------------------------------------------------------- judgement
def test_fallback_that_cannot_pass_keeps_the_smallest_drop_and_records_every_attempt(quantised, tmp_path):
    q = quantised("drift")
    named_only = QuantSettings.create(tolerance_pts=-1.0, fallback=("named-scopes",))
    recs = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                                     eval_y=q["eval_y"], metadata={}, settings=named_only))
    # a tolerance of "gain 1 point" cannot be met; with no discordant pair the miss is not
    # significant, so the verdict is inconclusive (never ok), with the interval in the message
    for path in ("model.int8-static.ts", "model.int8-static.onnx"):
        r = recs[path]
        assert r["status"] in ("failed-tolerance", "inconclusive") and "tolerance" in r["failure"]
        assert r["retention"]["verdict"] == r["status"] and "McNemar p" in r["failure"]
        assert [a["excluded"] for a in r["attempts"]] == [[], list(SENSITIVE_SCOPES)]
        assert [a["stage"] for a in r["attempts"]] == ["default", "named-scopes"]
        first, second = r["attempts"]
        assert first["int8_mac_share"] > second["int8_mac_share"]
        assert second["int8_mac_share_cost"] == pytest.approx(first["int8_mac_share"] - second["int8_mac_share"], abs=1e-6)
        assert second["bought_back_pts"] == pytest.approx(first["drop_pts"] - second["drop_pts"], abs=1e-3)
        kept = first if first["drop_pts"] <= second["drop_pts"] else second     # the earlier on a tie
        assert r["excluded"] == kept["excluded"] and r["fallback"]["chosen"] == kept["label"]
        assert "no attempt within the tolerance" in r["fallback"]["why"]
        assert r["sha256"] == sha256_file(tmp_path / path)     # the kept file is the one named
    for path in ("model.int8-dynamic.ts", "model.int8-dynamic.onnx"):   # no fallback for dynamic
        assert recs[path]["status"] in ("failed-tolerance", "inconclusive") and "attempts" not in recs[path]


def test_named_scopes_kept_in_float_leave_their_ops_float(quantised, tmp_path):
    q = quantised("drift")
    s = QuantSettings.create(modes=("static",), tolerance_pts=100.0, float_scopes=SENSITIVE_SCOPES)
    recs = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                                     eval_y=q["eval_y"], metadata={}, settings=s))
    for path in ("model.int8-static.ts", "model.int8-static.onnx"):
        assert recs[path]["excluded"] == list(SENSITIVE_SCOPES) and "attempts" not in recs[path]
        assert sorted(recs[path]["float_island_modules"]) == ["diff.conv", "enc_r.stem.0", "head.0", "head.3"]
    ops = {n.name: n.op_type for n in onnx.load(str(tmp_path / "model.int8-static.onnx")).graph.node}
    excluded_ops = sorted(ops[n] for n in recs["model.int8-static.onnx"]["excluded_nodes"])
    assert {"Abs", "Sub", "Conv", "Gemm"} <= set(excluded_ops) and excluded_ops.count("Gemm") == 2
    ts_census = recs["model.int8-static.ts"]["op_census"]
    assert ts_census["fn.abs"] == 1 and ts_census["Linear"] == 2      # float nn.Linear head, float abs


def test_broken_variant_changes_retention(quantised, tmp_path):
    """ONNX variants of a deliberately broken export (the head always says class 1) must show
    the damage and fail the tolerance; the TorchScript variants of the right model do not. The
    tolerance (25 pts) is set so that both outcomes are certain on every host: the broken file drops
    54 pts (22 of 48 samples wrong, significant at any int8 numerics), while the right model's int8
    would have to flip 13 of these 48 near-boundary samples to miss it (AVX2: 2 flipped). At 10 pts
    (5 flips) the outcome was the host's int8 rounding on random weights."""
    q = quantised("raw-only")
    broken = copy.deepcopy(q["model"])
    with torch.no_grad():
        broken.head[-1].bias[1] += 1e4
    wrong = export_onnx(broken, tmp_path / "wrong.onnx", broken.config.input_shape)
    named_only = QuantSettings.create(modes=("static",), tolerance_pts=25.0, fallback=("named-scopes",))
    recs = by_name(quantize_variants(q["model"], wrong, tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                                     eval_y=q["eval_y"], metadata={}, settings=named_only))
    share_1 = float(q["eval_y"].mean())
    ort_ = recs["model.int8-static.onnx"]
    assert ort_["accuracy"] == pytest.approx(share_1) and ort_["top1_agreement"] == pytest.approx(share_1)
    assert ort_["accuracy_delta"] == pytest.approx(share_1 - 1.0)
    assert ort_["status"] == "failed-tolerance" and [a["excluded"] for a in ort_["attempts"]] == [[], ["head"]]
    assert recs["model.int8-static.ts"]["status"] == "ok"
    # labels flipped: same predictions, complementary accuracy (binary task)
    flipped = by_name(quantize_variants(q["model"], q["onnx"], tmp_path / "flip", modes=("dynamic",),
                                        calib_x=q["calib_x"], eval_x=q["eval_x"], eval_y=1 - q["eval_y"],
                                        metadata={}, tolerance_pts=100.0))
    for path, r in flipped.items():
        assert r["accuracy"] == pytest.approx(1.0 - q["recs"][path]["accuracy"])
        assert r["top1_agreement"] == pytest.approx(q["recs"][path]["top1_agreement"])


def test_random_weights_skip_the_judgement(quantised, tmp_path):
    q = quantised("drift")
    recs = quantize_variants(q["model"], q["onnx"], tmp_path, modes=("dynamic",), calib_x=q["calib_x"],
                             eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={}, tolerance_pts=-1.0,
                             weights="random-init")
    assert len(recs) == 2
    for r in recs:
        assert r["status"] == "ok" and r["tolerance"] == "not-applied"
        assert r["accuracy_note"] == "random weights: retention not meaningful"
        assert r["top1_agreement"] is not None and "attempts" not in r
        assert r["accuracy"] is None and r["f1"] is None and r["accuracy_delta"] is None


def test_one_failing_variant_does_not_stop_the_others(quantised, tmp_path):
    q = quantised("raw-only")
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"not an onnx model")
    recs = by_name(quantize_variants(q["model"], bad, tmp_path / "out", calib_x=q["calib_x"], eval_x=q["eval_x"],
                                     eval_y=q["eval_y"], metadata={}, tolerance_pts=100.0))
    for path in ("model.int8-dynamic.onnx", "model.int8-static.onnx"):
        assert recs[path]["status"] == "failed" and recs[path]["error"]
        assert recs[path]["sha256"] is None
    for path in ("model.int8-dynamic.ts", "model.int8-static.ts"):
        assert recs[path]["status"] == "ok"


def test_bad_arguments(quantised, tmp_path):
    q = quantised("raw-only")
    kw = dict(calib_x=q["calib_x"], eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={})
    with pytest.raises(ValueError, match="mode"):
        quantize_variants(q["model"], q["onnx"], tmp_path, modes=("fp16",), **kw)
    with pytest.raises(ValueError, match="calibration"):
        quantize_variants(q["model"], q["onnx"], tmp_path, calibration="kl", **kw)
    with pytest.raises(ValueError, match="ort_activation"):
        quantize_variants(q["model"], q["onnx"], tmp_path, ort_activation="fp8", **kw)
    with pytest.raises(FileNotFoundError):
        quantize_variants(q["model"], tmp_path / "missing.onnx", tmp_path, **kw)


# --------------------------------------------------------------------------- building blocks
@pytest.mark.parametrize("method", ["percentile", "entropy"])
def test_histogram_calibration_methods(quantised, tmp_path, method):
    q = quantised("raw-only")
    pre = preprocess(q["onnx"], tmp_path / "pre.onnx")
    quantize_onnx_static(pre, tmp_path / "q.onnx", q["calib_x"][:16], calibration=method)
    m = onnx.load(str(tmp_path / "q.onnx"))
    assert qdq_unwrapped_convs(m) == [] and onnx_census(m)["int8_mac_share"] == 1.0


def test_uint8_activations_for_onnx_static(quantised, tmp_path):
    q = quantised("raw-only")
    recs = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, modes=("static",), calib_x=q["calib_x"],
                                     eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={}, tolerance_pts=100.0,
                                     ort_activation="uint8"))
    r = recs["model.int8-static.onnx"]
    assert r["activation_dtype"] == "QUInt8" and r["int8_mac_share"] == 1.0
    m = onnx.load(str(tmp_path / "model.int8-static.onnx"))
    inits = {i.name: i for i in m.graph.initializer}
    zps = [inits[n.input[2]].data_type for n in m.graph.node if n.op_type == "QuantizeLinear" and n.input[0] != ""
           and not n.input[0].endswith(".weight")]
    assert zps and set(zps) == {TensorProto.UINT8}
    assert recs["model.int8-static.ts"]["activation_dtype"] == "quint8"


def test_calibration_reader_feeds_the_requested_samples():
    x = np.arange(10 * 2 * 2 * 2, dtype=np.float32).reshape(10, 2, 2, 2)
    sel = select_calibration(x, 7)
    reader = NumpyCalibrationReader(sel, "bands", batch_size=3)
    got = [b["bands"] for b in reader]
    assert [len(b) for b in got] == [3, 3, 1] and np.array_equal(np.concatenate(got), x[:7])
    reader.rewind()
    assert reader.get_next()["bands"].shape == (3, 2, 2, 2)
    with pytest.raises(ValueError):
        select_calibration(x[:0])


def test_scope_matching_on_exported_graph(quantised):
    q = quantised("drift")
    m = onnx.load(str(q["onnx"]))
    ops = {n.name: n.op_type for n in m.graph.node}
    diff = sorted(ops[n] for n in nodes_in_scopes(m, ["diff"]))
    assert diff == ["Abs", "Conv", "Relu", "Sub"]
    assert [ops[n] for n in nodes_in_scopes(m, ["enc_r.stem.0"])] == ["Conv"]
    assert sorted(ops[n] for n in nodes_in_scopes(m, ["head"])) == ["Gemm", "Gemm", "Relu"]
    assert "Div" in {ops[n] for n in nodes_in_scopes(m, ["ratios"])}


def test_float_module_macs_match_conv_formula():
    torch.manual_seed(0)
    model = create_model("raw-only", "tiny").eval()
    macs = float_module_macs(model, np.zeros(model.config.input_shape, np.float32))
    stem = model.enc_x.stem[0]
    h, w = model.config.input_shape[2:]
    assert macs["enc_x.stem.0"] == stem.out_channels * h * w * stem.in_channels * 9   # 3x3 stride 1 stem
