"""Deploy-side loader: light imports, integrity checks, corrupt files, external data, inputs."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drift_edge import runtime
from drift_edge.errors import BadInput
from drift_edge.runtime import IntegrityError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def export_dir(tiny_exports):
    """The session's random-init tiny DRIFT export (read-only: tests copy it before changing it)."""
    return tiny_exports / "tiny" / "drift"


def _copy(export_dir, tmp_path) -> Path:
    d = tmp_path / "drift"
    shutil.copytree(export_dir, d)
    return d


def _x(n=3, seed=0):
    return np.random.default_rng(seed).uniform(0, 0.7, size=(n, 6, 32, 32)).astype(np.float32)


@pytest.mark.slow
def test_import_does_not_pull_models_or_torch():
    code = ("import sys, drift_edge.runtime as r; "
            "bad = [m for m in ('drift_edge.models', 'drift_edge.train', 'drift_edge.export', 'torch', "
            "'onnxruntime', 'onnx') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.slow
def test_onnx_path_does_not_import_torch(export_dir):
    code = ("import sys, numpy as np, drift_edge.runtime as r; "
            f"c = r.load({str(export_dir / 'manifest.json')!r}, runtime='onnxruntime'); "
            "p = c.predict(np.full((6, 32, 32), 0.2, np.float32)); "
            "assert abs(p.probabilities.sum() - 1) < 1e-5; "
            "sys.exit(1 if 'torch' in sys.modules or 'drift_edge.models' in sys.modules else 0)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_classify_both_runtimes_match_eager(export_dir):
    import torch
    from drift_edge.checkpoint import load_checkpoint

    model, _ = load_checkpoint(export_dir / "model.safetensors")
    x = _x()
    with torch.no_grad():
        ref = torch.softmax(model(torch.from_numpy(x)), 1).numpy()
    for rt, name in (("onnxruntime", "model.onnx"), ("torchscript", "model.ts")):
        clf = runtime.load(export_dir / "manifest.json", runtime=rt)
        assert clf.verified and clf.path.name == name and clf.class_names == ["soil", "oil"]
        pred = clf.predict(x)
        np.testing.assert_allclose(pred.probabilities, ref, atol=1e-5)
        assert pred.labels == [["soil", "oil"][i] for i in ref.argmax(1)]
        single = clf.predict(x[0])
        assert single.probabilities.shape == (2,) and isinstance(single.labels, str)
    # manifest default prefers ONNX Runtime fp32; a directory works as well
    assert runtime.load(export_dir).runtime == "onnxruntime"


def test_embedded_metadata_readable_without_runtime(export_dir):
    man = json.loads((export_dir / "manifest.json").read_text())
    for name in ("model.ts", "model.onnx"):
        meta = runtime.read_metadata(export_dir / name)
        assert meta["ratio_pairs"] == man["ratio_pairs"] and meta["normalization"] == man["normalization"]
        assert meta["weights"] == "random-init" and meta["input"]["shape"] == ["N", 6, 32, 32]


def test_bare_artifact_loads_unverified(export_dir, tmp_path):
    for name in ("model.onnx", "model.ts"):
        shutil.copyfile(export_dir / name, tmp_path / name)
        code = name.endswith(".ts")             # TorchScript is code: a bare file has no signature
        if code:
            with pytest.raises(BadInput, match="not made by this installation"):
                runtime.load(tmp_path / name)
        clf = runtime.load(tmp_path / name, allow_code=code)
        assert not clf.verified and clf.n_bands == 6
        assert clf.predict(_x(2)).probabilities.shape == (2, 2)


@pytest.mark.parametrize("name", ["model.onnx", "model.ts"])
def test_tampered_artifact_refused(export_dir, tmp_path, name):
    d = _copy(export_dir, tmp_path)
    data = bytearray((d / name).read_bytes())
    data[len(data) // 2] ^= 0x01          # same size, one bit flipped
    (d / name).write_bytes(bytes(data))
    rt = "onnxruntime" if name.endswith(".onnx") else "torchscript"
    with pytest.raises(IntegrityError, match="sha256"):
        runtime.load(d / "manifest.json", runtime=rt)
    with pytest.raises(IntegrityError, match="sha256"):
        runtime.load(d / name)           # the manifest beside it lists it
    (d / name).write_bytes(bytes(data[:-10]))
    with pytest.raises(IntegrityError, match="size"):
        runtime.load(d / "manifest.json", runtime=rt)


def test_corrupt_files_refused(tmp_path):
    (tmp_path / "model.onnx").write_bytes(b"\x08\x07not really protobuf" * 50)
    with pytest.raises(runtime.BadInput, match="corrupt|cannot load"):
        runtime.load(tmp_path / "model.onnx")
    (tmp_path / "model.ts").write_bytes(b"PK\x03\x04 truncated zip")
    with pytest.raises(runtime.BadInput, match="corrupt"):
        runtime.load(tmp_path / "model.ts")


def test_manifest_path_escape_refused(export_dir, tmp_path):
    d = _copy(export_dir, tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    man["artifacts"][1]["path"] = "../../etc/model.onnx"
    (d / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(runtime.BadInput, match="not a plain relative path inside the export folder"):
        runtime.load(d / "manifest.json", runtime="onnxruntime")


def _external_model(path: Path, location: str):
    from onnx import TensorProto, helper

    w = helper.make_tensor("w", TensorProto.FLOAT, [1], [2.0])
    w.ClearField("float_data")
    w.data_location = TensorProto.EXTERNAL
    for k, v in (("location", location), ("offset", "0"), ("length", "4")):
        e = w.external_data.add()
        e.key, e.value = k, v
    g = helper.make_graph([helper.make_node("Mul", ["bands", "w"], ["logits"])], "g",
                          [helper.make_tensor_value_info("bands", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1])], [w])
    m = helper.make_model(g)
    path.write_bytes(m.SerializeToString())


@pytest.mark.parametrize("location", ["../outside.bin", "/etc/passwd", "sub/../../x.bin"])
def test_external_data_outside_model_dir_refused(tmp_path, location):
    d = tmp_path / "m"
    d.mkdir()
    (tmp_path / "outside.bin").write_bytes(b"\x00\x00\x00\x40")
    _external_model(d / "model.onnx", location)
    with pytest.raises(runtime.BadInput, match="outside the model's directory"):
        runtime.check_external_data(d / "model.onnx")


def test_external_data_inside_model_dir_allowed(tmp_path):
    _external_model(tmp_path / "model.onnx", "weights.bin")
    (tmp_path / "weights.bin").write_bytes(b"\x00\x00\x00\x40")
    assert runtime.check_external_data(tmp_path / "model.onnx") == ["weights.bin"]


def test_input_validation(export_dir):
    clf = runtime.load(export_dir / "manifest.json", runtime="onnxruntime")
    x = _x(2)
    with pytest.raises(ValueError, match="6 bands"):
        clf.predict(x[:, :5])
    with pytest.raises(ValueError, match="dtype uint16"):
        clf.predict((x * 65535).astype(np.uint16))
    bad = x.copy()
    bad[1, 2, 3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN/Inf"):
        clf.predict(bad)
    bad[1, 2, 3, 4] = np.inf
    with pytest.raises(ValueError, match="NaN/Inf"):
        clf.predict(bad)
    with pytest.raises(ValueError, match="32x32"):
        clf.predict(np.zeros((1, 6, 16, 16), np.float32))
    with pytest.raises(ValueError, match="shape"):
        clf.predict(np.zeros((6, 32), np.float32))
    # float64 is accepted and cast; dark and saturated frames give finite probabilities
    edge = np.stack([np.zeros((6, 32, 32)), np.ones((6, 32, 32))])
    p = clf.predict(edge).probabilities
    assert np.isfinite(p).all() and np.allclose(p.sum(1), 1.0, atol=1e-5)


def test_a_large_batch_runs_in_bounded_chunks_with_the_same_logits(export_dir, monkeypatch):
    """predict hands the runtime at most runtime.CHUNK samples per call (a runtime holds every
    activation of its batch: ~10x the input for one call on a large N), in order, and the joined
    logits are those of one call."""
    clf = runtime.load(export_dir / "manifest.json", runtime="onnxruntime")
    x = _x(2 * runtime.CHUNK + 5, seed=3)
    whole = np.asarray(clf.session.run(x), np.float32)
    seen, run = [], clf.session.run
    monkeypatch.setattr(clf.session, "run", lambda part: seen.append(len(part)) or run(part))
    p = clf.predict(x)
    assert seen == [runtime.CHUNK, runtime.CHUNK, 5]
    assert np.allclose(p.logits, whole, atol=1e-5) and p.indices.tolist() == whole.argmax(1).tolist()


def test_a_chunk_with_logits_of_the_wrong_shape_is_refused(export_dir, monkeypatch):
    clf = runtime.load(export_dir / "manifest.json", runtime="onnxruntime")
    run = clf.session.run
    monkeypatch.setattr(clf.session, "run", lambda part: run(part)[:, :1])
    with pytest.raises(runtime.BadInput, match="does not match its metadata"):
        clf.predict(_x(runtime.CHUNK + 1))


def test_failed_variant_not_selected_unless_allowed(export_dir, tmp_path):
    d = _copy(export_dir, tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    for a in man["artifacts"]:
        if a["runtime"] == "onnxruntime":
            a["status"] = "failed-tolerance"
    (d / "manifest.json").write_text(json.dumps(man))
    assert runtime.load(d).runtime == "torchscript"          # falls back to the artifact that passed
    with pytest.raises(runtime.BadInput, match="no usable artifact"):
        runtime.load(d, runtime="onnxruntime")
    assert runtime.load(d, runtime="onnxruntime", allow_failed=True).verified
