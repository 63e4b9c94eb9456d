"""The held-out side at edge size: generated chunk by chunk into one (file-backed when large)
array, handed out as views, the same samples whichever way it is made."""
from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from drift_edge import data
from drift_edge.data import DEFAULT_SPLIT_SIZES, backing, synthetic
from drift_edge.errors import BadInput

from cli_run import run


def test_edge_held_out_side_can_judge_a_one_point_tolerance():
    assert DEFAULT_SPLIT_SIZES["edge"][1] >= 2000


def test_a_large_array_lives_in_a_temporary_file(monkeypatch):
    monkeypatch.setattr(backing, "IN_MEMORY_BYTES", 1000)
    a = backing.allocate((10, 6, 8, 8))
    assert isinstance(a, np.memmap) and a.shape == (10, 6, 8, 8) and a.dtype == np.float32
    a[:] = 1.5
    assert float(a.sum()) == 1.5 * a.size
    assert not isinstance(backing.allocate((2, 2)), np.memmap)


def test_chunked_file_backed_split_equals_the_in_memory_one(monkeypatch):
    ref = synthetic.generate_split("rededge-p", 150, 300, (16, 16), seed=5)
    monkeypatch.setattr(backing, "IN_MEMORY_BYTES", 1 << 10)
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
    from drift_edge.parity import with_cases_subset
    x = np.arange(7 * 2, dtype=np.float32).reshape(7, 2)
    ref, names, y = x * 10, [f"n{i}" for i in range(7)], np.array([0, 1, 0, 1, 0])
    sx, sref, snames, sy = with_cases_subset(x, ref, names, 2, y, [1, 4])
    assert snames == ["n0", "n1", "n3", "n6"] and sy.tolist() == [1, 0]
    assert np.array_equal(sx, x[[0, 1, 3, 6]]) and np.array_equal(sref, ref[[0, 1, 3, 6]])
    assert with_cases_subset(x, ref, None, 2, None, [0])[2:] == (None, None)


@pytest.mark.slow
def test_fp32_artifacts_validated_on_a_subset_record_how_many(tmp_path, monkeypatch):
    from drift_edge.export import evalset, export_arch
    monkeypatch.setitem(evalset.N_PARITY, "tiny", 20)
    m = export_arch("raw-only", "tiny", tmp_path, random_init=True, quantize="static", progress=False,
                    ort_activation="uint8", formats=("onnx", "openvino"))
    fp32 = {a["runtime"]: a for a in m["artifacts"] if a["precision"] == "fp32"}
    assert fp32["onnxruntime"]["accuracy_n_samples"] == fp32["openvino"]["accuracy_n_samples"] == 20
    assert fp32["onnxruntime"]["parity"]["n_samples"] == fp32["openvino"]["parity"]["n_samples"]
    int8 = [a for a in m["artifacts"] if a["precision"] == "int8-static" and a["runtime"] == "onnxruntime"]
    assert "accuracy_n_samples" not in int8[0]                      # int8 is judged on every sample


def _capture_temp_files(monkeypatch):
    made = []
    real = backing.tempfile.TemporaryFile

    def temporary_file(*a, **k):
        made.append(real(*a, **k))
        return made[-1]
    monkeypatch.setattr(backing.tempfile, "TemporaryFile", temporary_file)
    return made


def test_a_file_backed_array_has_its_blocks_reserved_before_it_is_written(monkeypatch):
    # a sparse file (truncated to size) faults with SIGBUS when the folder fills mid-write
    monkeypatch.setattr(backing, "IN_MEMORY_BYTES", 1 << 10)
    made = _capture_temp_files(monkeypatch)
    a = backing.allocate((64, 6, 16, 16))
    assert isinstance(a, np.memmap) and len(made) == 1
    st = os.fstat(made[0].fileno())
    assert st.st_size == a.nbytes and st.st_blocks * 512 >= a.nbytes


def _full_temporary_folder(monkeypatch):
    monkeypatch.setattr(backing, "IN_MEMORY_BYTES", 1 << 10)

    def no_room(fd, nbytes):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(backing, "reserve", no_room)


def test_a_full_temporary_folder_keeps_the_array_in_memory_when_memory_has_room(monkeypatch):
    _full_temporary_folder(monkeypatch)
    monkeypatch.setattr(backing, "available_memory", lambda: 1 << 30)
    made = _capture_temp_files(monkeypatch)
    a = backing.allocate((64, 6, 16, 16))
    assert type(a) is np.ndarray and a.shape == (64, 6, 16, 16)
    assert made and made[0].closed                         # the refused file is not kept open


def test_a_full_temporary_folder_and_no_memory_is_bad_input_naming_tmpdir_and_the_size(monkeypatch, tmp_path):
    _full_temporary_folder(monkeypatch)
    monkeypatch.setattr(backing, "available_memory", lambda: 1 << 10)
    monkeypatch.setattr(backing.tempfile, "tempdir", str(tmp_path))
    with pytest.raises(BadInput) as e:
        backing.allocate((1024, 6, 32, 32))
    msg = str(e.value)
    assert "\n" not in msg and str(tmp_path) in msg and "TMPDIR" in msg and "24 MiB" in msg
    assert "No space left" in msg


def test_train_on_a_full_temporary_folder_exits_2_before_any_work(monkeypatch, capsys, tmp_path):
    _full_temporary_folder(monkeypatch)
    monkeypatch.setattr(backing, "available_memory", lambda: 1 << 10)
    monkeypatch.setattr(data, "_CACHE", {})            # generate, whatever an earlier test made
    out = tmp_path / "ckpt"
    assert run("train", "--preset", "tiny", "--arch", "raw-only", "--seeds", "42", "--epochs", "1",
               "--n-samples", "64", "--n-test", "64", "--out", out, "--no-progress") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "TMPDIR" in err
    assert not out.exists()
