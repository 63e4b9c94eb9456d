"""The census at load (#36): an ONNX or OpenVINO record's file must hold the graph its precision says
(drift_edge.artifacts.check_census, run on the verified bytes by Artifact.read_verified). A manifest
whose int8 record points at the fp32 file (re-hashed, so sha256 and size agree) used to be timed and
labelled int8; it is refused in one line (exit 2) naming the record, its precision and what the file
holds. The ONNX census reads the protobuf wire format with the standard library, so the slim deploy
install (no onnx) refuses the same file."""
from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from drift_edge import runtime
from drift_edge.artifacts import IntegrityError, check_census, onnx_op_types
from drift_edge.errors import BadInput

REPO = Path(__file__).resolve().parents[1]
FILES = {("onnxruntime", "fp32"): "model.onnx", ("onnxruntime", "int8-static"): "model.int8-static.onnx",
         ("onnxruntime", "int8-dynamic"): "model.int8-dynamic.onnx",
         ("openvino", "fp32"): "model.xml", ("openvino", "int8-static"): "model.int8-static.xml"}


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory):
    """Random-init tiny DRIFT: ONNX fp32 / int8-static / int8-dynamic and OpenVINO fp32 / int8-static
    (read-only: tests copy it before changing it)."""
    from drift_edge.export import export_arch
    root = tmp_path_factory.mktemp("census-exports")
    export_arch("drift", "tiny", root, random_init=True, formats=("onnx", "openvino"), quantize=("dynamic", "static"),
                progress=False, ort_activation="uint8")
    return root / "tiny" / "drift"


def _copy(export_dir: Path, tmp_path: Path) -> Path:
    d = tmp_path / "tiny" / "drift"
    shutil.copytree(export_dir, d)
    return d


def _ref(path: Path) -> dict:
    return {"path": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "bytes": path.stat().st_size}


def _point(folder: Path, runtime_: str, precision: str, at: str) -> None:
    """The manifest's ``runtime_/precision`` record made to name file ``at`` (sha256, size and the
    OpenVINO companion re-recorded): what an edit that keeps integrity leaves."""
    mp = folder / "manifest.json"
    m = json.loads(mp.read_text())
    rec = next(a for a in m["artifacts"] if a["runtime"] == runtime_ and a["precision"] == precision)
    rec.update(_ref(folder / at))
    if runtime_ == "openvino":
        rec["companions"] = [_ref((folder / at).with_suffix(".bin"))]
    mp.write_text(json.dumps(m))


def _x(n=2):
    return np.random.default_rng(0).uniform(0, 0.6, (n, 6, 32, 32)).astype(np.float32)


def test_the_wire_census_counts_the_ops_onnx_reads(export_dir):
    onnx = pytest.importorskip("onnx")
    for (rt, _), name in FILES.items():
        if rt == "onnxruntime":
            data = (export_dir / name).read_bytes()
            assert onnx_op_types(data) == dict(Counter(n.op_type for n in onnx.load_from_string(data).graph.node))


def test_every_record_of_an_untouched_export_loads_and_runs(export_dir):
    for (rt, prec) in FILES:
        clf = runtime.load(export_dir, runtime=rt, precision=prec, allow_failed=True)
        assert clf.precision == prec and clf.predict(_x()).probabilities.shape == (2, 2)


@pytest.mark.parametrize("rt, prec, at, holds", [
    ("onnxruntime", "int8-static", "model.onnx", "an fp32 graph"),
    ("onnxruntime", "int8-dynamic", "model.onnx", "an fp32 graph"),
    ("onnxruntime", "fp32", "model.int8-static.onnx", "an int8-static graph: DequantizeLinear"),
    ("onnxruntime", "int8-static", "model.int8-dynamic.onnx", "an int8-dynamic graph"),
    ("onnxruntime", "int8-dynamic", "model.int8-static.onnx", "an int8-static graph"),
    ("openvino", "int8-static", "model.xml", "a float IR: no FakeQuantize layer"),
    ("openvino", "fp32", "model.int8-static.xml", "an int8 IR: 40 FakeQuantize layers"),
])
def test_a_record_pointing_at_a_file_of_another_precision_is_refused(export_dir, tmp_path, rt, prec, at, holds):
    d = _copy(export_dir, tmp_path)
    _point(d, rt, prec, at)
    with pytest.raises(IntegrityError) as e:
        runtime.load(d, runtime=rt, precision=prec, allow_failed=True)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{d / at}: its manifest record is {rt} {prec}, but the file holds {holds}"), msg
    assert msg.endswith("re-export it")


def test_the_cli_refuses_it_in_one_line_with_exit_2(export_dir, tmp_path, capsys):
    from drift_edge.deploy_cli import main
    d = _copy(export_dir, tmp_path)
    _point(d, "onnxruntime", "int8-static", "model.onnx")
    np.save(tmp_path / "x.npy", _x())
    assert main(["predict", str(d), "--input", str(tmp_path / "x.npy"), "--precision", "int8-static"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "onnxruntime int8-static" in err and "an fp32 graph" in err, err


SLIM = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "onnx", "onnxscript", "openvino", "nncf", "safetensors"):
            raise ImportError("not in the slim install: " + name)
sys.meta_path.insert(0, Block())
from drift_edge.deploy_cli import main
sys.exit(main(["predict", sys.argv[1], "--input", sys.argv[2], "--precision", sys.argv[3]]))
"""


def test_the_slim_install_takes_the_same_census_without_onnx(export_dir, tmp_path):
    d = _copy(export_dir, tmp_path)
    np.save(tmp_path / "x.npy", _x())
    ok = subprocess.run([sys.executable, "-c", SLIM, str(d), str(tmp_path / "x.npy"), "int8-static"],
                        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    _point(d, "onnxruntime", "int8-static", "model.onnx")
    bad = subprocess.run([sys.executable, "-c", SLIM, str(d), str(tmp_path / "x.npy"), "int8-static"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert bad.returncode == 2, bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "an fp32 graph" in bad.stderr, bad.stderr


def test_a_broken_protobuf_is_bad_input_not_a_crash(export_dir):
    data = (export_dir / "model.onnx").read_bytes()
    with pytest.raises(BadInput, match="corrupt or not an ONNX model"):
        onnx_op_types(data[: len(data) // 2], "model.onnx")
    with pytest.raises(BadInput, match="corrupt or not an ONNX model"):
        onnx_op_types(b"\x3a\xff\xff\xff\xff\x0f", "model.onnx")      # graph field longer than the file


def test_the_census_counts_every_int8_op_of_the_onnx_graph_helpers():
    """The ops drift_edge.backends.onnx_graph counts as int8 by construction are quantised for the census."""
    from drift_edge.census import _onnx_census
    from drift_edge.backends.onnx_graph import _ONNX_COMPUTE
    from drift_edge.records import ArtifactRecord

    def node(op: str) -> bytes:              # NodeProto {op_type: op} inside GraphProto.node inside ModelProto.graph
        n = b"\x22" + bytes([len(op)]) + op.encode()
        g = b"\x0a" + bytes([len(n)]) + n
        return b"\x3a" + bytes([len(g)]) + g
    for op, (_, _, is_int) in _ONNX_COMPUTE.items():
        assert (_onnx_census(node(op), "m.onnx")[0] != "float") == is_int, op
    rec = ArtifactRecord.from_dict({"path": "model.onnx", "runtime": "onnxruntime", "precision": "fp32",
                                    "sha256": "0" * 64, "bytes": 1})
    check_census(rec, node("Conv"), "model.onnx")
    with pytest.raises(IntegrityError, match="an int8-static graph: QLinearConv 1"):
        check_census(rec, node("QLinearConv"), "model.onnx")
