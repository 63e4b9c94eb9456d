"""ONNX Runtime int8 judged by what ONNX Runtime really runs: the op census AFTER its graph
optimisation (``ort_optimized_census``), one claim per test, in the manner of ONNX Runtime's own
quantisation tests (``check_op_type_count``). Also: the U8S8/S8S8 ``auto`` choice, settings,
random-init records and the TorchScript descriptor concatenation.

Tiny preset, random weights; labels are the fp32 model's own argmax (see tests/test_quantize.py).
"""
from __future__ import annotations

import dataclasses
import json
import platform
import warnings

import numpy as np
import onnx
import pytest
import torch
from onnxruntime.quantization import QuantType

from drift_edge.errors import BadInput
from drift_edge.hostinfo import int8_saturates
from drift_edge.models import create_model
from drift_edge.backends.onnxruntime.variants import quantize_variants
from drift_edge.quantize import QuantSettings
from drift_edge.backends.onnxruntime.activation import pick_activation
from drift_edge.quantize.settings import TimingPlan
from drift_edge.backends.onnxruntime.census import ort_optimized_census
from drift_edge.backends.onnx_graph import in_scopes, module_path
from drift_edge.backends.onnxruntime.quantize import HAS_CALIBRATION_CACHE, preprocess, quantize_onnx_static, run_onnx
from drift_edge.backends.calibration import FLOAT_FRONTEND
from drift_edge.backends.torchscript.quantize import (cat_consumers, fx_traceable, run_torch,
                                                  torch_static)
from drift_edge.backends.torchscript.session import file_session as torchscript_file_session

from builders import assert_op_counts, by_name, export_onnx, make_data

CAT_WARNING = "All inputs of this cat operator must share the same quantization parameters"
#: int8 static against fp32 on the tiny models: max |logit error| relative to max |fp32 logit|
#: (measured 0.07 drift, 0.02 raw-only) and mean logit cosine (measured >= 0.998)
MAX_REL_LOGIT_ERROR = 0.15
MIN_MEAN_COSINE = 0.99
X86 = platform.machine().lower() in ("x86_64", "amd64")


def fp32_counts(path) -> dict:
    """Conv count and the Adds outside the float front-end of the exported fp32 graph."""
    g = onnx.load(str(path)).graph
    convs = [n for n in g.node if n.op_type == "Conv"]
    adds = [n for n in g.node if n.op_type == "Add"]
    frontend_adds = [n for n in adds if in_scopes(module_path(n), FLOAT_FRONTEND)]
    return {"conv": len(convs), "add": len(adds), "frontend_add": len(frontend_adds)}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Per architecture: tiny model, fp32 ONNX, and every int8 variant (no fallback). ONNX static
    with uint8 activations, the x86 choice, so that graph claims do not hang on a timing; ``auto``
    has its own fixture."""
    cache = {}

    def get(arch):
        if arch not in cache:
            torch.manual_seed(0)
            model = create_model(arch, "tiny").eval()
            d = tmp_path_factory.mktemp(f"ort-{arch}")
            calib_x, eval_x, eval_y = make_data(model)
            onnx_path = export_onnx(model, d / "model.onnx", model.config.input_shape)
            recs = quantize_variants(model, onnx_path, d, calib_x=calib_x, eval_x=eval_x, eval_y=eval_y,
                                     metadata={"arch": arch, "preset": "tiny"}, tolerance_pts=100.0,
                                     ort_activation="uint8")
            cache[arch] = dict(model=model, dir=d, onnx=onnx_path, recs=by_name(recs), eval_x=eval_x,
                               eval_y=eval_y, calib_x=calib_x, fp32=fp32_counts(onnx_path))
        return cache[arch]
    return get


def static_census(q) -> dict:
    return q["recs"]["model.int8-static.onnx"]["ort_optimized_census"]


# --------------------------------------------------------------------------- static: what really runs
@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_static_onnx_has_no_convinteger_after_ort_optimisation(tiny, arch):
    assert_op_counts(static_census(tiny(arch)), ConvInteger=0)


@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_static_onnx_every_conv_outside_the_float_frontend_is_qlinearconv(tiny, arch):
    q = tiny(arch)
    assert_op_counts(static_census(q), QLinearConv=q["fp32"]["conv"], float_conv=0, float_conv_unexpected=0)


@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_static_onnx_residual_adds_are_qlinearadd(tiny, arch):
    q = tiny(arch)
    n = q["fp32"]
    assert_op_counts(static_census(q), QLinearAdd=n["add"] - n["frontend_add"], float_add=n["frontend_add"])


@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_static_onnx_head_runs_as_qgemm(tiny, arch):
    assert_op_counts(static_census(tiny(arch)), QGemm=2, float_gemm=0)


@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_layout_transposes_appear_only_at_level_all(tiny, arch):
    """The NHWC layout transform (and its Transposes) belongs to ORT_ENABLE_ALL; the QDQ fusion
    decisions are already made at ORT_ENABLE_EXTENDED, so both levels agree on the convolutions."""
    c = static_census(tiny(arch))
    assert c["extended"]["Transpose"] == 0 < c["Transpose"]
    assert c["extended"]["QLinearConv"] == c["QLinearConv"] and c["extended"]["float_conv"] == c["float_conv"]


@pytest.mark.parametrize("arch", ["drift", pytest.param("raw-only", marks=pytest.mark.isa_sensitive)])
def test_static_onnx_is_numerically_close_to_fp32(tiny, arch):
    q = tiny(arch)
    ref = run_torch(q["model"], q["eval_x"])
    out = run_onnx(q["dir"] / "model.int8-static.onnx", q["eval_x"])
    rel = np.abs(out - ref).max() / np.abs(ref).max()
    cos = float(((out * ref).sum(1) / (np.linalg.norm(out, axis=1) * np.linalg.norm(ref, axis=1))).mean())
    assert rel <= MAX_REL_LOGIT_ERROR, f"max logit error {rel:.3f} of the fp32 logit range"
    assert cos >= MIN_MEAN_COSINE, f"mean logit cosine {cos:.4f}"


@pytest.mark.parametrize("arch", ["drift", "raw-only"])
def test_dynamic_onnx_runs_convinteger(tiny, arch):
    q = tiny(arch)
    c = q["recs"]["model.int8-dynamic.onnx"]["ort_optimized_census"]
    assert_op_counts(c, ConvInteger=q["fp32"]["conv"], QLinearConv=0, float_conv=0)


def test_every_onnx_int8_record_carries_the_optimised_census(tiny):
    recs = tiny("drift")["recs"]
    for path in ("model.int8-static.onnx", "model.int8-dynamic.onnx"):
        c = recs[path]["ort_optimized_census"]
        assert c["level"] == "ORT_ENABLE_ALL" and sum(c["op_counts"].values()) > 0
        assert {"QLinearConv", "ConvInteger", "float_conv", "QLinearAdd", "float_add", "Transpose",
                "QuantizeLinear", "DequantizeLinear", "float_conv_nodes", "float_conv_unexpected"} <= set(c)
    for path in ("model.int8-static.ts", "model.int8-dynamic.ts"):
        assert "ort_optimized_census" not in recs[path]


# --------------------------------------------------------------------------- auto activation
@pytest.fixture(scope="module")
def auto(tiny, tmp_path_factory):
    """Tiny drift, ONNX static with the default ``ort_activation="auto"``."""
    q = tiny("drift")
    d = tmp_path_factory.mktemp("ort-auto")
    recs = by_name(quantize_variants(q["model"], q["onnx"], d, modes=("static",), calib_x=q["calib_x"],
                                     eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={}, tolerance_pts=100.0))
    return recs["model.int8-static.onnx"], d


def test_auto_activation_records_its_measurement(auto):
    r, d = auto
    choice = r["activation_choice"]
    assert choice["chosen"] in ("uint8", "int8") and choice["how"]
    assert set(choice["p50_ms"]) == {"uint8", "int8"} and all(v > 0 for v in choice["p50_ms"].values())
    assert all(len(v) == choice["plan"]["rounds"] for v in choice["round_p50_ms"].values())
    assert r["activation_dtype"] == {"uint8": "QUInt8", "int8": "QInt8"}[choice["chosen"]]
    meta = json.loads({p.key: p.value for p in onnx.load(str(d / r["path"])).metadata_props}["drift_edge"])
    assert meta["quantization"]["activation_choice"]["chosen"] == choice["chosen"]


def test_auto_keeps_the_candidate_it_measured(auto):
    r, _ = auto
    assert r["ort_optimized_census"]["QLinearConv"] == r["activation_choice"]["optimized_graph"][
        r["activation_choice"]["chosen"]]["QLinearConv"]


@pytest.mark.skipif(not X86, reason="the S8S8 fusion gap is a property of ONNX Runtime's x86 optimiser")
def test_auto_candidates_differ_in_the_optimised_graph_on_x86(auto):
    g = auto[0]["activation_choice"]["optimized_graph"]
    assert g["uint8"]["float_conv"] == 0 < g["int8"]["float_conv"]


def test_pick_activation_prefers_the_faster_candidate():
    assert pick_activation({"uint8": 10.0, "int8": 20.0}, {"uint8": 0, "int8": 5}, tie_margin=0.05,
                           default="int8")[0] == "uint8"
    assert pick_activation({"uint8": 20.0, "int8": 10.0}, {"uint8": 0, "int8": 5}, tie_margin=0.05,
                           default="uint8")[0] == "int8"


def test_pick_activation_within_the_margin_prefers_fewer_float_convs_then_the_default():
    assert pick_activation({"uint8": 10.2, "int8": 10.0}, {"uint8": 0, "int8": 5}, tie_margin=0.05,
                           default="int8")[0] == "uint8"
    assert pick_activation({"uint8": 10.2, "int8": 10.0}, {"uint8": 0, "int8": 0}, tie_margin=0.05,
                           default="uint8")[0] == "uint8"


@pytest.mark.skipif(not X86, reason="the S8S8 fusion gap is a property of ONNX Runtime's x86 optimiser")
def test_forced_int8_activations_make_float_convs_visible(tiny, tmp_path):
    q = tiny("raw-only")
    r = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, modes=("static",), calib_x=q["calib_x"],
                                  eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={}, tolerance_pts=100.0,
                                  ort_activation="int8"))["model.int8-static.onnx"]
    c = r["ort_optimized_census"]
    assert r["activation_choice"] == {"chosen": "int8", "how": "requested"} and r["activation_dtype"] == "QInt8"
    assert c["float_conv_unexpected"] > 0 and len(c["float_conv_unexpected_nodes"]) == c["float_conv_unexpected"]
    assert any("run in float after ONNX Runtime optimisation" in w for w in r["warnings"])


def test_fallback_float_convs_are_expected_not_unexpected(tiny, tmp_path):
    q = tiny("drift")
    named = QuantSettings.create(modes=("static",), tolerance_pts=100.0, ort_activation="uint8",
                                 float_scopes=("enc_r.stem.0", "diff", "head"))
    r = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                                  eval_y=q["eval_y"], metadata={}, settings=named))["model.int8-static.onnx"]
    c = r["ort_optimized_census"]
    assert r["excluded"] == ["enc_r.stem.0", "diff", "head"]
    assert c["float_conv"] == 2 and c["float_conv_unexpected"] == 0        # enc_r.stem.0, diff.conv
    assert set(c["float_conv_nodes"]) <= set(r["excluded_nodes"])


# --------------------------------------------------------------------------- building blocks
@pytest.mark.skipif(not HAS_CALIBRATION_CACHE, reason="onnxruntime without calibration_cache_path")
def test_calibration_cache_gives_the_same_model_as_calibrating_again(tiny, tmp_path):
    q = tiny("raw-only")
    pre = preprocess(q["onnx"], tmp_path / "pre.onnx")
    cache = tmp_path / "calib.json"
    quantize_onnx_static(pre, tmp_path / "a.onnx", q["calib_x"], calibration_cache=cache)
    assert cache.is_file()
    quantize_onnx_static(pre, tmp_path / "b.onnx", q["calib_x"][:1], calibration_cache=cache)  # ranges from cache
    quantize_onnx_static(pre, tmp_path / "c.onnx", q["calib_x"])

    def scales(p):
        m = onnx.load(str(p))
        return {i.name: onnx.numpy_helper.to_array(i).tolist() for i in m.graph.initializer if i.name.endswith("_scale")}
    assert scales(tmp_path / "a.onnx") == scales(tmp_path / "b.onnx") == scales(tmp_path / "c.onnx")


def test_preprocess_keeps_the_exported_graph_when_bn_is_already_folded(tiny, tmp_path):
    q = tiny("drift")
    pre = preprocess(q["onnx"], tmp_path / "pre.onnx")
    names = [n.name for n in onnx.load(str(q["onnx"])).graph.node]
    assert [n.name for n in onnx.load(str(pre)).graph.node] == names


def test_ort_census_names_the_float_convs_of_a_float_model(tiny):
    q = tiny("raw-only")
    c = ort_optimized_census(q["onnx"], expected_float_scopes=("enc_x.stem",))
    assert c["float_conv"] == q["fp32"]["conv"] == len(c["float_conv_nodes"])
    assert c["float_conv_unexpected"] == q["fp32"]["conv"] - 1 and c["QLinearConv"] == 0


def test_explicit_uint8_matches_the_quant_type(tiny, tmp_path):
    q = tiny("raw-only")
    pre = preprocess(q["onnx"], tmp_path / "pre.onnx")
    quantize_onnx_static(pre, tmp_path / "u.onnx", q["calib_x"], activation_type=QuantType.QUInt8)
    m = onnx.load(str(tmp_path / "u.onnx"))
    inits = {i.name: i for i in m.graph.initializer}
    zps = {inits[n.input[2]].data_type for n in m.graph.node if n.op_type == "QuantizeLinear"}
    assert zps == {onnx.TensorProto.UINT8}


# --------------------------------------------------------------------------- settings and records
def test_settings_are_frozen_and_validated():
    s = QuantSettings.create()
    assert s.ort_activation == "auto" and s.reduce_range == int8_saturates() and s.judged
    assert isinstance(s.timing, TimingPlan)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.calibration = "entropy"
    for bad in (dict(ort_activation="fp8"), dict(weights="pretrained"), dict(n_calib=0), dict(modes="fp16"),
                dict(calibration="kl")):
        with pytest.raises(BadInput):
            QuantSettings.create(**bad)
    assert not QuantSettings.create(weights="random-init").judged


#: the ISA flags of one host of each class (drift_edge.hostinfo.ISA_FLAGS; every other flag False)
CLASS_FLAGS = {"avx2": {"avx2"}, "avx512": {"avx2", "avx512f"}, "avx512_vnni": {"avx2", "avx512f", "avx512_vnni"},
               "amx": {"avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16"},
               "neon_dotprod": {"asimd", "asimddp"}}


@pytest.fixture
def host_of_class(monkeypatch):
    """Make drift_edge read the ISA flags of a host of the given class (hostinfo.isa_flags is what
    host_class, int8_saturates and isa_record read), so a choice made from the host is tested on
    every class from any host."""
    from drift_edge import hostinfo

    def become(cls: str) -> None:
        flags = {f: f in CLASS_FLAGS[cls] for f in hostinfo.ISA_FLAGS}
        monkeypatch.setattr(hostinfo, "isa_flags", lambda: dict(flags))
        assert hostinfo.host_class() == cls and hostinfo.isa_record()["host_class"] == cls
    return become


@pytest.mark.parametrize("cls, saturates", [("avx2", True), ("avx512", True), ("avx512_vnni", False), ("amx", False),
                                            ("neon_dotprod", False)])
def test_reduce_range_defaults_to_the_host_class(host_of_class, cls, saturates):
    host_of_class(cls)
    assert int8_saturates() is saturates and QuantSettings.create().reduce_range is saturates
    assert QuantSettings.create(reduce_range=not saturates).reduce_range is (not saturates)   # asked for: kept


@pytest.mark.parametrize("cls", ["avx2", "avx512_vnni"])
def test_the_weights_stage_follows_the_host_class(tiny, tmp_path, host_of_class, cls):
    """A tolerance no build meets (-1 pt) climbs the weights stage: where U8S8 products saturate
    (AVX2) the first build has 7-bit weights and ONNX Runtime retries with uint8 weights at 8 bits
    (U8U8); where they do not (VNNI) the first has 8-bit weights and 7-bit is what is tried."""
    host_of_class(cls)
    q = tiny("raw-only")
    s = QuantSettings.create(modes=("static",), tolerance_pts=-1.0, ort_activation="uint8", fallback=("weights",))
    recs = by_name(quantize_variants(q["model"], q["onnx"], tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                                     eval_y=q["eval_y"], metadata={}, settings=s))
    ort_, ts = recs["model.int8-static.onnx"], recs["model.int8-static.ts"]
    first = cls == "avx2"       # the first build's reduce_range; the kept build's is the record's
    rr = {"default": first, "per-tensor weights": first, "7-bit weights (reduce_range)": True,
          "uint8 weights, 8-bit without saturation (U8U8)": False}
    assert s.reduce_range is first and ort_["host_isa"]["host_class"] == cls
    for r in (ort_, ts):
        assert r["reduce_range"] is rr[r.get("fallback", {}).get("chosen", "default")]
    tried = [(a["stage"], a["label"]) for a in ort_["attempts"]]
    if cls == "avx2":
        assert tried == [("default", "default"), ("weights", "uint8 weights, 8-bit without saturation (U8U8)"),
                         ("weights", "per-tensor weights")]
        assert "attempts" not in ts      # TorchScript has no U8U8: its 7-bit first build is all it has
    else:
        assert tried == [("default", "default"), ("weights", "7-bit weights (reduce_range)"),
                         ("weights", "per-tensor weights")]
        assert [(a["stage"], a["label"]) for a in ts["attempts"]] == [("default", "default"),
                                                                      ("weights", "7-bit weights (reduce_range)")]


def test_settings_object_replaces_the_keyword_knobs(tiny, tmp_path):
    q = tiny("raw-only")
    s = QuantSettings.create(modes=("dynamic",), weights="random-init")
    recs = quantize_variants(q["model"], q["onnx"], tmp_path, calib_x=q["calib_x"], eval_x=q["eval_x"],
                             eval_y=q["eval_y"], metadata={}, settings=s)
    assert [r["precision"] for r in recs] == ["int8-dynamic", "int8-dynamic"]


def test_random_init_records_carry_no_accuracy(tiny, tmp_path):
    q = tiny("raw-only")
    recs = quantize_variants(q["model"], q["onnx"], tmp_path, modes=("static",), calib_x=q["calib_x"],
                             eval_x=q["eval_x"], eval_y=q["eval_y"], metadata={}, tolerance_pts=-1.0,
                             weights="random-init", ort_activation="uint8")
    for r in recs:
        assert r["status"] == "ok" and r["tolerance"] == "not-applied" and "attempts" not in r
        assert r["accuracy"] is None and r["f1"] is None and r["accuracy_delta"] is None
        assert r["top1_agreement"] is not None and r["logit_cosine"] is not None


# --------------------------------------------------------------------------- TorchScript descriptor cat
@pytest.mark.isa_sensitive
@pytest.mark.parametrize("arch", ["drift", "concat-fusion"])
def test_torch_static_descriptor_cat_raises_no_qparams_warning(tiny, arch):
    torch.manual_seed(0)
    model = create_model(arch, "tiny").eval()
    calib_x, eval_x, _ = make_data(model, n_calib=16, n_eval=8)
    qmodel, _ = torch_static(model, calib_x)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_torch(qmodel, eval_x)
    assert not [w for w in caught if CAT_WARNING in str(w.message)]


def test_saved_torchscript_static_drift_raises_no_qparams_warning(tiny):
    q = tiny("drift")
    assert not any(CAT_WARNING in w for w in q["recs"]["model.int8-static.ts"].get("warnings", []))
    ts = torchscript_file_session(q["dir"] / "model.int8-static.ts")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ts.run(q["eval_x"][:4])
    assert not [w for w in caught if CAT_WARNING in str(w.message)]


def test_cat_consumers_are_the_descriptor_heads():
    for arch, expected in (("drift", ["head.0"]), ("concat-fusion", ["head.0"]), ("raw-only", [])):
        assert cat_consumers(fx_traceable(create_model(arch, "tiny"))) == expected
