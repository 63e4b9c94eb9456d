"""The held-out side at edge size: generated chunk by chunk into one (file-backed when large)
array, handed out as views, the same samples whichever way it is made."""
from __future__ import annotations

import numpy as np
import pytest

from drift_edge.data import DEFAULT_SPLIT_SIZES, synthetic


def test_edge_held_out_side_can_judge_a_one_point_tolerance():
    assert DEFAULT_SPLIT_SIZES["edge"][1] >= 2000


def test_a_large_array_lives_in_a_temporary_file(monkeypatch):
    monkeypatch.setattr(synthetic, "IN_MEMORY_BYTES", 1000)
    a = synthetic.allocate((10, 6, 8, 8))
    assert isinstance(a, np.memmap) and a.shape == (10, 6, 8, 8) and a.dtype == np.float32
    a[:] = 1.5
    assert float(a.sum()) == 1.5 * a.size
    assert not isinstance(synthetic.allocate((2, 2)), np.memmap)


def test_chunked_file_backed_split_equals_the_in_memory_one(monkeypatch):
    ref = synthetic.generate_split("rededge-p", 150, 300, (16, 16), seed=5)
    monkeypatch.setattr(synthetic, "IN_MEMORY_BYTES", 1 << 10)
    sp = synthetic.generate_split("rededge-p", 150, 300, (16, 16), seed=5)
    assert isinstance(sp.x, np.memmap)
    assert np.array_equal(np.asarray(sp.x), np.asarray(ref.x)) and np.array_equal(sp.y, ref.y)
    assert list(sp.sequences) == list(ref.sequences)
    test = synthetic.side_view(sp.x, sp.test_idx)
    assert np.shares_memory(test, sp.x) and len(test) == 300          # a view, not a copy
    alone = synthetic.generate_side("rededge-p", "test", 300, (16, 16), seed=5)[0]
    assert np.array_equal(np.asarray(test), alone)                  # the side alone is the same samples


def test_side_view_copies_only_what_is_not_a_range():
    x = np.arange(20).reshape(10, 2)
    assert np.shares_memory(synthetic.side_view(x, np.arange(3, 7)), x)
    picked = synthetic.side_view(x, np.array([1, 4, 5]))
    assert not np.shares_memory(picked, x) and picked[:, 0].tolist() == [2, 8, 10]


def test_train_only_split_has_the_same_training_side():
    full = synthetic.generate_split("rededge-p", 96, 48, (16, 16), seed=2)
    alone = synthetic.generate_split("rededge-p", 96, 48, (16, 16), seed=2, train_only=True)
    assert len(alone.test_idx) == 0 and alone.spec == full.spec
    assert np.array_equal(alone.x, full.x[:96]) and np.array_equal(alone.y, full.y[:96])


def test_with_cases_subset_keeps_the_edge_cases_and_the_picked_samples():
    from drift_edge.export.validate import with_cases_subset
    x = np.arange(7 * 2, dtype=np.float32).reshape(7, 2)
    ref, names, y = x * 10, [f"n{i}" for i in range(7)], np.array([0, 1, 0, 1, 0])
    sx, sref, snames, sy = with_cases_subset(x, ref, names, 2, y, [1, 4])
    assert snames == ["n0", "n1", "n3", "n6"] and sy.tolist() == [1, 0]
    assert np.array_equal(sx, x[[0, 1, 3, 6]]) and np.array_equal(sref, ref[[0, 1, 3, 6]])
    assert with_cases_subset(x, ref, None, 2, None, [0])[2:] == (None, None)


@pytest.mark.slow
def test_fp32_artifacts_validated_on_a_subset_record_how_many(tmp_path, monkeypatch):
    from drift_edge.export import export_arch, pipeline
    monkeypatch.setitem(pipeline.N_PARITY, "tiny", 20)
    m = export_arch("raw-only", "tiny", tmp_path, random_init=True, quantize="static", progress=False,
                    ort_activation="uint8", formats=("onnx", "openvino"))
    fp32 = {a["runtime"]: a for a in m["artifacts"] if a["precision"] == "fp32"}
    assert fp32["onnxruntime"]["accuracy_n_samples"] == fp32["openvino"]["accuracy_n_samples"] == 20
    assert fp32["onnxruntime"]["parity"]["n_samples"] == fp32["openvino"]["parity"]["n_samples"]
    int8 = [a for a in m["artifacts"] if a["precision"] == "int8-static" and a["runtime"] == "onnxruntime"]
    assert "accuracy_n_samples" not in int8[0]                      # int8 is judged on every sample
