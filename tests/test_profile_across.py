"""The profile's runtime-by-runtime comparison and the ExecuTorch event trace's reading, from
constructed inputs (they run on any host, ExecuTorch installed or not): XNNPACK operator names
give the ATen operator, kernel and precision; operators in execution order map to the eager
model's layers, and not at all where the counts disagree; the same model on two runtimes lines up
group by group with the model's multiply-adds, whichever runtime attributed them."""
from __future__ import annotations

import pytest

from drift_edge.backends.executorch.profile import op_of
from drift_edge.profile.aggregate import node_rows
from drift_edge.profile.compare import across
from drift_edge.profile.layers import UNMAPPED, LayerMap, order_paths
from drift_edge.profile.schema import validate_profile


@pytest.mark.parametrize("event,op,kernel,precision", [
    ("Convolution (NHWC, QC8) IGEMM #3", "xnnpack::convolution", "Convolution (NHWC, QC8) IGEMM", "int8"),
    ("Convolution (NHWC, F32) IGEMM #41", "xnnpack::convolution", "Convolution (NHWC, F32) IGEMM", "fp32"),
    ("Fully Connected (NC, QS8, QC8W) GEMM #1", "xnnpack::linear", "Fully Connected (NC, QS8, QC8W) GEMM", "int8"),
    ("Transpose (ND, X32) #5", "xnnpack::permute", "Transpose (ND, X32)", "fp32"),
    ("Convert (NC) #2", "xnnpack::dequantize", "Convert (NC)", None),
    ("Mean (ND) Reduce2 #3", "xnnpack::mean", "Mean (ND) Reduce2", None),
    ("native_call_index_select.out", "aten::index_select", "portable index_select.out", None),
])
def test_an_xnnpack_event_names_its_aten_op_kernel_and_precision(event, op, kernel, precision):
    assert op_of(event) == (op, kernel, precision)


# the order XNNPACK ran edge DRIFT's int8 .pte in (ETDump), cut to one block per stream
XNN = ["xnnpack::relu", "aten::index_select", "aten::index_select",             # clamp(x, 0), the ratio gathers
       "xnnpack::sub", "xnnpack::mul", "xnnpack::dequantize", "xnnpack::permute",  # norm_raw, quantise, NHWC
       "xnnpack::convolution", "xnnpack::max_pool2d", "xnnpack::convolution", "xnnpack::convolution",
       "xnnpack::add", "xnnpack::relu", "xnnpack::dequantize",                   # the block closes
       "xnnpack::add", "xnnpack::div", "xnnpack::sub", "xnnpack::mul",           # ratios: + eps, /, norm_ratio
       "xnnpack::convolution", "xnnpack::sub", "xnnpack::abs", "xnnpack::convolution",
       "xnnpack::mean", "xnnpack::linear"]
EAGER = [("enc_x.stem.0", 100), ("enc_x.stages.0.0.residual.0", 50), ("enc_x.stages.0.0.residual.3", 50),
         ("enc_r.stem.0", 200), ("diff.conv", 30), ("head.0", 5)]


def test_xnnpack_operators_in_execution_order_map_to_the_eager_layers():
    got = order_paths(XNN, [p for p, _ in EAGER])
    assert got[7:9] == ["enc_x.stem.0", "enc_x.stem.0"]                    # the stem's max pool stays with it
    assert got[11:14] == ["enc_x.stages.0.0.residual.3"] * 3                # add, ReLU, dequantise: the block's
    assert got[14:18] == ["ratios"] * 4                                    # the add after the ReLU is the ratios'
    assert got[18:22] == ["enc_r.stem.0", "diff.conv", "diff.conv", "diff.conv"]
    assert got[22:] == ["pool", "head.0"]


def _nodes(ops):
    return [{"name": f"{i}:{op}", "op_type": op, "order": i, "precision": "int8", "ms": 1.0, "calls": 1.0}
            for i, op in enumerate(ops)]


def test_operators_are_mapped_by_order_only_one_for_one_with_the_eager_calls():
    layers = LayerMap(order=list(EAGER))
    rows = node_rows({"nodes": _nodes(XNN)}, layers)
    convs = [r for r in rows if r["kind"] == "compute"]
    assert [r["macs"] for r in convs] == [m for _, m in EAGER] and all(r["layer"] != UNMAPPED for r in rows)
    one_more = XNN[:8] + ["xnnpack::convolution"] + XNN[8:]                # a count the eager model does not have
    rows = node_rows({"nodes": _nodes(one_more)}, layers)
    assert {r["layer"] for r in rows} == {UNMAPPED}                        # nothing is guessed


def _g(ms, macs=0, compute_ms=0.0):
    return {"ms": ms, "compute_ms": compute_ms, "macs": macs}


def _p(runtime, p50, groups, note=None):
    return {"arch": "drift", "precision": "int8-static", "threads": 1, "runtime": runtime, "bench_p50_ms": p50,
            "node_sum_p50_ms": sum(g["ms"] for g in groups.values()), "groups": groups, "latency_note": note}


def test_two_runtimes_line_up_group_by_group_against_the_fastest():
    ort = _p("onnxruntime", 20.0, {"ratio stem": _g(5.0, 10**9, 5.0), "raw stage 1": _g(2.0, 0, 2.0),
                                   "front-end": _g(1.4)})
    et = _p("executorch", 35.0, {"ratio stem": _g(8.0, 10**9, 8.0), "raw stage 1": _g(3.0, 2 * 10**8, 3.0),
                                 "front-end": _g(1.0)}, note="x86 XNNPACK, not the Arm target")
    lone = {**_p("openvino", 9.0, {"head": _g(0.1)}), "precision": "fp32"}   # one runtime only: no comparison
    (a,) = across([et, ort, lone], {1: {"int8": {"gflops_per_s": 500.0}}})
    assert a["fastest"] == "onnxruntime" and a["runtimes"] == ["onnxruntime", "executorch"]
    by = {g["group"]: g for g in a["groups"]}
    assert by["ratio stem"]["excess_ms"] == {"executorch": pytest.approx(3.0)}
    assert by["front-end"]["excess_ms"]["executorch"] == pytest.approx(-0.4)
    # raw stage 1's MACs come from the runtime that attributed them (ORT's renamed conv has none)
    assert by["raw stage 1"]["peak_fraction"]["onnxruntime"] == pytest.approx(2 * 2e8 / 2e-3 / 1e9 / 500)
    (s,) = a["slower"]
    assert s["vs_fastest"] == pytest.approx(1.75) and [g["group"] for g in s["groups"]] == ["ratio stem", "raw stage 1"]
    assert s["groups"][0]["share"] == pytest.approx(3.0 / 4.0)
    assert s["compute_gflops_per_s"] == pytest.approx(2 * 1.2e9 / 11e-3 / 1e9)
    assert a["latency_notes"] == {"executorch": "x86 XNNPACK, not the Arm target"}


def test_a_profile_with_a_malformed_runtime_comparison_is_refused():
    doc = {"kind": "drift-edge-profile", "schema_version": 1, "host": {}, "settings": {"preset": "tiny"},
           "profiles": [], "comparisons": [], "across": [{"arch": "drift", "precision": "fp32", "threads": 1,
                                                          "fastest": "onnxruntime", "runtimes": [], "groups": [{}]}]}
    errs = validate_profile(doc)
    assert "across[0].slower is missing or not a list" in errs and any("across[0].groups[0].ms" in e for e in errs)
    doc.pop("across")
    assert validate_profile(doc) == []                       # written before the comparison existed


def _conv_graph():
    """X -> c1 -> ReLU (a1) -> c2 (t2); X -> c3 (t3); t2 + t3 -> ReLU (out, two candidates);
    a1 -> c4 (t4); t4 + a1 -> ReLU (out2, one candidate)."""
    import numpy as np
    import onnx
    from onnx import TensorProto, helper, numpy_helper
    w = lambda name, k: numpy_helper.from_array(np.zeros((4, 4, k, k), np.float32), name)  # noqa: E731
    conv = lambda name, x, wt, y, k: helper.make_node("Conv", [x, wt], [y], name=name, pads=[k // 2] * 4)  # noqa: E731
    nodes = [conv("c1", "X", "W1", "t1", 3), helper.make_node("Relu", ["t1"], ["a1"], name="r1"),
             conv("c2", "a1", "W2", "t2", 3), conv("c3", "X", "W3", "t3", 1),
             helper.make_node("Add", ["t2", "t3"], ["s"], name="add1"), helper.make_node("Relu", ["s"], ["out"], name="r2"),
             conv("c4", "a1", "W4", "t4", 3), helper.make_node("Add", ["t4", "a1"], ["s2"], name="add2"),
             helper.make_node("Relu", ["s2"], ["out2"], name="r3")]
    g = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("X", TensorProto.FLOAT, [1, 4, 8, 8])],
                          [helper.make_tensor_value_info(o, TensorProto.FLOAT, None) for o in ("out", "out2")],
                          [w("W1", 3), w("W2", 3), w("W3", 1), w("W4", 3)])
    return onnx.helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])


def test_a_convolution_named_after_the_tensor_it_writes_keeps_its_multiply_adds():
    """ONNX Runtime names an NCHWc convolution after its output tensor, or that of the ReLU / add it
    fused (`relu_15_nchwc`, `getitem_6_nchwc`); its MACs are found through that tensor, and a
    tensor two convolutions could have written says nothing."""
    lm = LayerMap.from_onnx(_conv_graph())
    m3, m1 = 8 * 8 * 4 * 4 * 9, 8 * 8 * 4 * 4
    assert lm.macs_of("a1_nchwc") == m3                       # c1 + its ReLU
    assert lm.macs_of("t3_nchwc") == m1                       # c3, named after its own output
    assert lm.macs_of("out2_nchwc") == m3                     # c4 + add + ReLU
    assert lm.macs_of("out_nchwc") is None                    # c2 or c3: not guessed
    assert lm.macs_of("c2") == m3                             # by its own name, as before


@pytest.mark.parametrize("error,code", [("BadInput: <bytes>: ExecuTorch is not usable here (No module named "
                                         "'executorch'); pip install 'drift-edge[executorch]'", 2),
                                        ("RuntimeError: the event trace holds no operator events", 3)])
def test_profile_exit_code_when_no_variant_could_be_profiled(monkeypatch, tmp_path, capsys, error, code):
    """Every variant failed in its worker: a runtime this host cannot use exits 2 and writes
    nothing; any other failure exits 3 (never 1)."""
    from drift_edge import profile as prof
    from drift_edge.cli import main
    doc = {"profiles": [], "comparisons": [], "across": [], "skipped": [], "failed": [
        {"arch": "drift", "runtime": "executorch", "precision": "fp32", "threads": 1, "status": "failed-profile",
         "error": error}]}
    monkeypatch.setattr(prof, "run_profile", lambda **kw: doc)
    rc = main(["profile", "--exports", str(tmp_path), "--reports", str(tmp_path / "reports"), "--no-progress"])
    assert rc == code and "no variant could be profiled" in capsys.readouterr().err
    assert (tmp_path / "reports").exists() == (code == 3)
