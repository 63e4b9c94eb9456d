"""TorchScript and .pt2 are code: they load only when made by this installation (a signature with
its key) or with allow_code / --trust-code; ONNX and OpenVINO IR load without (drift_edge.trust)."""
from __future__ import annotations

import json
import os
import shutil
import stat

import pytest

from cli_run import run
from drift_edge import runtime
from drift_edge.errors import BadInput
from drift_edge.trust import key_path, load_key, made_here, sign


def copied(tiny_exports, tmp_path, arch="raw-only"):
    dst = tmp_path / "exports" / "tiny" / arch
    shutil.copytree(tiny_exports / "tiny" / arch, dst)
    return dst


def records(d):
    return json.loads((d / "manifest.json").read_text())["artifacts"]


def test_the_key_is_private_and_never_replaced():
    first = load_key(create=True)
    assert first is not None and len(first) == 32
    assert stat.S_IMODE(os.stat(key_path()).st_mode) == 0o600
    assert load_key(create=True) == first


def test_code_made_here_loads_and_graphs_need_no_signature(tiny_exports):
    d = tiny_exports / "tiny" / "raw-only"
    ts = next(r for r in records(d) if r["runtime"] == "torchscript")
    assert ts["signature"]["scheme"].startswith("hmac-sha256") and made_here(ts)
    assert runtime.load(d, runtime="torchscript", precision="fp32").predict(
        __import__("numpy").zeros((1, 6, 32, 32), "float32")).labels
    assert all("signature" not in r for r in records(d) if r["runtime"] in ("onnxruntime", "openvino"))


def test_code_from_another_installation_is_refused_unless_trusted(tiny_exports, tmp_path, monkeypatch):
    d = copied(tiny_exports, tmp_path)
    monkeypatch.setenv("DRIFT_EDGE_KEY_FILE", str(tmp_path / "other-machine.key"))     # another installation
    with pytest.raises(BadInput, match="was not made by this installation.*--trust-code"):
        runtime.load(d, runtime="torchscript", precision="fp32")
    assert runtime.load(d, runtime="torchscript", precision="fp32", allow_code=True).runtime == "torchscript"
    assert runtime.load(d, runtime="onnxruntime", precision="fp32").runtime == "onnxruntime"


def test_a_manifest_edited_to_point_at_another_file_loses_its_signature(tiny_exports, tmp_path):
    d = copied(tiny_exports, tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    ts = next(r for r in man["artifacts"] if r["runtime"] == "torchscript" and r["precision"] == "fp32")
    other = next(r for r in man["artifacts"] if r["runtime"] == "torchscript" and r["precision"] != "fp32")
    ts.update(path=other["path"], sha256=other["sha256"], bytes=other["bytes"])    # consistent, but not signed so
    assert not made_here(ts, man) and made_here(other, man)
    assert sign(ts, man) != ts["signature"]


@pytest.mark.parametrize("command", ["bench", "robustness"])
def test_consumers_refuse_foreign_code_before_any_work_in_one_line(command, tiny_exports, tmp_path, monkeypatch,
                                                                   capsys):
    copied(tiny_exports, tmp_path)
    monkeypatch.setenv("DRIFT_EDGE_KEY_FILE", str(tmp_path / "other-machine.key"))
    argv = [command, "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only"]
    if command == "bench":
        argv += ["--quick", "--threads", "1", "--reports", ""]
    else:
        argv += ["--n-samples", "8", "--json", tmp_path / "rob.json"]
    assert run(*argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not made by this installation" in err[0] and "--trust-code" in err[0]
    assert not (tmp_path / "rob.json").exists()
