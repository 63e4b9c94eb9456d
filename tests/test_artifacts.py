"""One verified way to an artifact: every consumer (runtime, bench, check, robustness, report)
refuses a manifest that leaves its export folder, a symlink out, a missing hash, a changed file.

Each case builds a hostile copy of a real tiny export and runs the consumer from the CLI (exit 2,
one line naming the problem) or through the library (BadInput)."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from drift_edge import artifacts, runtime
from drift_edge.errors import BadInput
from cli_run import run


@pytest.fixture
def root(tiny_exports, tmp_path):
    """A private copy of the drift export: ``<root>/tiny/drift/``."""
    dst = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "drift", dst / "tiny" / "drift")
    return dst


def _drift(root: Path) -> Path:
    return root / "tiny" / "drift"


def _edit(root: Path, fn) -> None:
    p = _drift(root) / "manifest.json"
    m = json.loads(p.read_text())
    fn(m)
    p.write_text(json.dumps(m))


def _rec(m, runtime="onnxruntime", precision="fp32"):
    return next(a for a in m["artifacts"] if (a["runtime"], a["precision"]) == (runtime, precision))


def _outside_model(root: Path) -> Path:
    """A valid model outside the export folder (a copy of the export's own ONNX)."""
    out = root.parent / "outside"
    out.mkdir(exist_ok=True)
    shutil.copyfile(_drift(root) / "model.onnx", out / "evil.onnx")
    return out / "evil.onnx"


def _escape(root):
    _outside_model(root)
    _edit(root, lambda m: _rec(m).update(path="../../../outside/evil.onnx", sha256=""))


def _absolute(root):
    _edit(root, lambda m: _rec(m).update(path="/etc/passwd"))


def _no_hash(root):
    _edit(root, lambda m: _rec(m).update(sha256=""))


def _no_size(root):
    _edit(root, lambda m: _rec(m).pop("bytes"))


def _symlink_out(root):
    evil = _outside_model(root)
    target = _drift(root) / "model.onnx"
    target.unlink()
    os.symlink(evil, target)


def _manifest_symlink_out(root):
    src = _drift(root) / "manifest.json"
    elsewhere = root.parent / "elsewhere.json"
    shutil.move(src, elsewhere)
    os.symlink(elsewhere, src)


def _checkpoint_escape(root):
    out = root.parent / "outside"
    out.mkdir(exist_ok=True)
    shutil.copyfile(_drift(root) / "model.safetensors", out / "ck.safetensors")
    _edit(root, lambda m: m["checkpoint"].update(path="../../../outside/ck.safetensors"))


def _flipped_byte(root):
    p = _drift(root) / "model.int8-static.onnx"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))


HOSTILE = {
    "path-escapes-folder": (_escape, "not a plain relative path"),
    "absolute-path": (_absolute, "not a plain relative path"),
    "empty-sha256": (_no_hash, "sha256 must be 64 hex digits"),
    "no-size": (_no_size, "bytes must be a non-negative integer"),
    "artifact-symlink-out": (_symlink_out, "outside the export folder"),
    "manifest-symlink-out": (_manifest_symlink_out, "symlink to a manifest outside"),
    "flipped-byte": (_flipped_byte, "sha256"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
@pytest.mark.parametrize("command", ["bench", "robustness", "check", "report"])
def test_consumers_refuse_a_hostile_export(root, tmp_path, case, command, capsys):
    make, words = HOSTILE[case]
    make(root)
    if command == "bench":
        argv = ["bench", "--exports", root, "--preset", "tiny", "--arch", "drift", "--runtime", "onnxruntime",
                "--threads", "1", "--quick", "--reports", "", "--no-progress"]
    elif command == "robustness":
        argv = ["robustness", "--exports", root, "--preset", "tiny", "--arch", "drift", "--n-samples", "4",
                "--json", tmp_path / "rob.json"]
    elif command == "check":
        prof = tmp_path / "p.toml"
        prof.write_text('preset = "tiny"\nthreads = [1]\narchs = ["drift"]\n'
                        'variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]\n'
                        '[measure]\nmode = "quick"\n[[budgets]]\nkind = "relative"\n'
                        'variant = "onnxruntime:int8-static"\nreference = "onnxruntime:fp32"\nmax_ratio = 100.0\n')
        argv = ["check", "--profile", prof, "--exports", root, "--reports", "", "--no-progress"]
    else:
        res = tmp_path / "r.json"
        res.write_text(json.dumps(_results_doc()))
        argv = ["report", "--results", res, "--exports", root, "--out", tmp_path / "rep"]
    assert run(*argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert "evil" not in capsys.readouterr().out


def _results_doc() -> dict:
    host = {"cpu_model": "x", "cores_logical": 2, "cores_physical": 2, "isa": {}, "versions": {},
            "loadavg_before": None, "loadavg_after": None, "gemm_gflops": {}}
    rec = {"arch": "drift", "preset": "tiny", "runtime": "onnxruntime", "precision": "fp32", "threads": 1,
           "batch": 1, "p50_ms": 1.0, "p90_ms": 1.1, "p99_ms": 1.2, "mean_ms": 1.0, "std_ms": 0.1, "min_ms": 0.9,
           "cv": 0.1, "n_runs": 10, "throughput_ips": 1000.0, "peak_rss_mb": 100.0, "cold_start_ms": 10.0,
           "file_bytes": 1, "params": 1, "gflops": 0.01, "gflops_per_s": 1.0, "peak_fraction": 0.1,
           "noisy": False, "oversubscribed": False, "weights": "random-init", "artifact": "model.onnx",
           "status": "ok"}
    return {"schema_version": 1, "host": host, "settings": {}, "results": [rec]}


@pytest.mark.parametrize("case", ["path-escapes-folder", "absolute-path", "empty-sha256", "flipped-byte"])
def test_runtime_load_refuses_a_hostile_manifest(root, case):
    make, words = HOSTILE[case]
    make(root)
    prec = "int8-static" if case == "flipped-byte" else "fp32"
    with pytest.raises(BadInput, match=words):
        runtime.load(_drift(root) / "manifest.json", runtime="onnxruntime", precision=prec)


def test_bench_refuses_a_checkpoint_outside_the_folder(root, capsys):
    _checkpoint_escape(root)
    assert run("bench", "--exports", root, "--preset", "tiny", "--arch", "drift", "--runtime", "torch",
               "--threads", "1", "--quick", "--reports", "", "--no-progress") == 2
    assert "not a plain relative path" in capsys.readouterr().err


def test_a_symlinked_artifact_is_refused_by_the_manifest_beside_the_given_path(root):
    """The manifest is looked up beside the path given, not beside the symlink's target (which
    has none): today's hole was loading it unverified."""
    _symlink_out(root)
    with pytest.raises(artifacts.ContainmentError, match="outside the export folder"):
        runtime.load(_drift(root) / "model.onnx")


def test_a_symlink_inside_the_folder_is_verified_like_a_file(root):
    d = _drift(root)
    os.replace(d / "model.onnx", d / "real.onnx")
    os.symlink("real.onnx", d / "model.onnx")
    clf = runtime.load(d / "manifest.json", runtime="onnxruntime", precision="fp32")
    assert clf.verified and clf.path == (d / "real.onnx").resolve()


def test_a_file_swapped_after_verification_is_not_loaded(root):
    """The bytes that are hashed are the bytes that are loaded (no check-then-use race)."""
    e = artifacts.open_export(_drift(root))
    art = e.artifact(e.select("onnxruntime", "fp32"))
    data = bytearray(art.path.read_bytes())
    data[-1] ^= 0x01
    art.path.write_bytes(bytes(data))              # same size: passes the size check
    with pytest.raises(artifacts.IntegrityError, match="sha256"):
        art.read_verified()


def test_a_bare_artifact_loads_unverified_for_ad_hoc_use_only(root, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copyfile(_drift(root) / "model.onnx", bare / "model.onnx")
    clf = runtime.load(bare / "model.onnx")
    assert not clf.verified
    x = np.full((1, 6, 32, 32), 0.2, np.float32)
    assert clf.predict(x).probabilities.shape == (1, 2)


def test_external_data_in_an_onnx_function_is_checked(tmp_path):
    from onnx import TensorProto, helper
    w = helper.make_tensor("w", TensorProto.FLOAT, [1], [2.0])
    w.ClearField("float_data")
    w.data_location = TensorProto.EXTERNAL
    for k, v in (("location", "../secret.bin"), ("offset", "0"), ("length", "4")):
        e = w.external_data.add()
        e.key, e.value = k, v
    const = helper.make_node("Constant", [], ["c"], value=w)
    mul = helper.make_node("Mul", ["x", "c"], ["y"])
    fn = helper.make_function("local", "F", ["x"], ["y"], [const, mul], [helper.make_opsetid("", 18)])
    g = helper.make_graph([helper.make_node("F", ["bands"], ["logits"], domain="local")], "g",
                          [helper.make_tensor_value_info("bands", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1])])
    m = helper.make_model(g, functions=[fn], opset_imports=[helper.make_opsetid("", 18),
                                                            helper.make_opsetid("local", 1)])
    (tmp_path / "model.onnx").write_bytes(m.SerializeToString())
    with pytest.raises(BadInput, match="outside the model's directory"):
        artifacts.check_external_data(tmp_path / "model.onnx")


@pytest.mark.parametrize("threads", [0, -1, 10**6, 1.5, True])
def test_runtime_load_refuses_an_unbounded_thread_count(root, threads):
    with pytest.raises(BadInput, match="threads"):
        runtime.load(_drift(root), threads=threads)


def test_bench_refuses_thread_counts_above_the_limit_before_any_work(root, capsys):
    assert run("bench", "--exports", root, "--preset", "tiny", "--threads", "10000", "--reports", "") == 2
    assert "outside 1.." in capsys.readouterr().err


def test_classifier_refuses_inputs_that_overflow_once_normalised(root):
    clf = runtime.load(_drift(root), runtime="onnxruntime", precision="fp32")
    x = np.full((1, 6, 32, 32), np.finfo(np.float32).max, np.float32)
    with pytest.raises(BadInput, match="overflow"):
        clf.predict(x)


def test_every_record_of_a_fresh_export_verifies(tiny_exports):
    for e in artifacts.find_exports(tiny_exports, "tiny"):
        assert e.checkpoint().is_file()
        for rec in e.records:
            if rec.has_file:
                assert e.verify(rec).verified
