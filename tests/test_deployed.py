"""One discovery of what can be run out of an export (drift_edge.deployed): bench and robustness
see the same verified variants, differ only in what they ask for, and a tampered record is
refused, not skipped."""
from __future__ import annotations

import json
import shutil

import pytest

from drift_edge.bench.discover import discover_variants
from drift_edge.deployed import Deployed, deployed_variants
from drift_edge.errors import BadInput
from drift_edge.fileio import sha256_file
from drift_edge.robustness import EVALUATED_STATUSES, find_variants


def test_bench_and_robustness_discover_the_same_verified_files(tiny_exports):
    everything, _ = deployed_variants(tiny_exports, "tiny", ["drift"], eager=True)
    bench, _ = discover_variants(tiny_exports, "tiny", ["drift"], ["torch", "onnxruntime", "torchscript", "openvino"],
                                 ["fp32", "bf16", "int8-static"])
    robust, _ = find_variants(tiny_exports, "tiny", ["drift"])
    assert all(isinstance(v, Deployed) for v in everything + bench + robust)
    assert everything[0].key == ("drift", "torch", "fp32") and everything[0].path.name == "model.safetensors"
    by_key = {v.key: v for v in everything}
    for v in bench + robust:
        assert by_key[v.key] == v and v.sha256 == sha256_file(v.path)
        assert v.input_shape == (6, 32, 32) and v.manifest_path == tiny_exports / "tiny" / "drift" / "manifest.json"
    assert {v.key for v in robust} == {k for k, v in by_key.items() if v.runtime != "torch"}


def test_what_is_asked_for_decides_and_what_has_no_file_is_a_skip_row(tiny_exports, tmp_path):
    dst = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", dst)
    man = json.loads((dst / "manifest.json").read_text())
    man["artifacts"].append({"path": "model.int8-x.onnx", "runtime": "onnxruntime", "precision": "bf16",
                             "status": "failed", "error": "boom"})
    (dst / "manifest.json").write_text(json.dumps(man))
    only, skipped = deployed_variants(tmp_path / "exports", "tiny", runtimes=["onnxruntime"], precisions=["fp32"])
    assert [v.key for v in only] == [("raw-only", "onnxruntime", "fp32")] and skipped == []
    _, skipped = deployed_variants(tmp_path / "exports", "tiny", runtimes=["onnxruntime"])
    (row,) = skipped
    assert (row["precision"], row["status"], row["reason"]) == ("bf16", "failed", "artifact file not written")
    _, skipped = deployed_variants(tmp_path / "exports", "tiny", statuses=EVALUATED_STATUSES)
    assert {(s["precision"], s["reason"]) for s in skipped if s["runtime"] == "onnxruntime"} == {("bf16", "boom")}
    (dst / "model.onnx").write_bytes(b"tampered")
    with pytest.raises(BadInput, match="sha256|size"):
        deployed_variants(tmp_path / "exports", "tiny")
