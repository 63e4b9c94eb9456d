"""Every ONNX Runtime session drift-edge opens on an artifact file (export validation, the int8
evaluation, the activation choice, the optimised-graph census) has the options of the session
that deploys (drift_edge.backends.onnxruntime.session.session_options)."""
from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper

from drift_edge.backends.onnxruntime import session as sessions


@pytest.fixture()
def relu(tmp_path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 6, 4, 4])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 6, 4, 4])
    g = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "g", [x], [y])
    path = tmp_path / "relu.onnx"
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_a_file_session_has_the_deploy_options(relu, tmp_path):
    s = sessions.file_session(relu, 2)
    o, want = s.get_session_options(), sessions.session_options(2)
    for k in ("intra_op_num_threads", "inter_op_num_threads", "execution_mode", "graph_optimization_level"):
        assert getattr(o, k) == getattr(want, k), k
    assert o.get_session_config_entry("session.intra_op.allow_spinning") == "1"
    assert o.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    ext = sessions.file_session(relu.read_bytes(), 1, level="extended", optimized_to=tmp_path / "o.onnx")
    assert ext.get_session_options().graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    assert (tmp_path / "o.onnx").is_file()
    with pytest.raises(ValueError, match="level must be one of"):
        sessions.file_session(relu, 1, level="basic")


def test_export_quantise_and_census_open_their_sessions_through_it(relu, monkeypatch):
    from drift_edge.backends.onnxruntime.export import onnx_session
    from drift_edge.backends.onnxruntime.activation import _session
    from drift_edge.backends.onnxruntime.quantize import run_onnx
    from drift_edge.backends.onnxruntime.census import optimized_graph
    calls = []
    real = sessions.file_session

    def spy(model, threads=None, **kw):
        calls.append((threads, kw.get("level", "all")))
        return real(model, threads, **kw)
    monkeypatch.setattr(sessions, "file_session", spy)
    x = np.random.default_rng(0).normal(size=(3, 6, 4, 4)).astype(np.float32)
    assert np.array_equal(run_onnx(relu, x, threads=2), np.maximum(x, 0))
    onnx_session(relu)
    _session(relu, 1)
    assert [n.op_type for n in optimized_graph(relu, "extended").graph.node] == ["Relu"]
    assert calls == [(2, "all"), (1, "all"), (1, "all"), (1, "extended")]
