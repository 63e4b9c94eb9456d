"""The metadata predict goes by must agree with the artifact's own signature, and a model's output
must have one row per input: a manifest or package that claims another input size, batch range or
class list is refused, never trusted (drift_edge.runtime.check_signature)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from drift_edge import runtime
from drift_edge.errors import BadInput
from drift_edge.backends import Session


@pytest.fixture
def export(tiny_exports, tmp_path):
    d = tmp_path / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    return d


def edit_manifest(d, **changes):
    m = json.loads((d / "manifest.json").read_text())
    for k, v in changes.items():
        m[k] = v
    (d / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize("runtime_name", ["onnxruntime", "openvino"])
def test_a_manifest_claiming_another_input_size_is_refused(export, runtime_name):
    m = json.loads((export / "manifest.json").read_text())
    edit_manifest(export, input={**m["input"], "shape": ["N", 6, 64, 64]})
    with pytest.raises(BadInput, match="takes input|differs from its manifest"):
        runtime.load(export, runtime=runtime_name, precision="fp32")


def test_a_manifest_claiming_other_classes_is_refused(export):
    edit_manifest(export, class_names=["soil", "water"])
    for rt in ("onnxruntime", "torchscript"):
        with pytest.raises(BadInput, match="embedded metadata .* differs from its manifest"):
            runtime.load(export, runtime=rt, precision="fp32")


def test_predict_refuses_an_output_without_one_row_per_input(export):
    clf = runtime.load(export, runtime="onnxruntime", precision="fp32")
    clf.session = Session(lambda x: np.zeros((1, 2), np.float32), clf.session.info)     # 1 row for any batch
    x = np.random.default_rng(0).uniform(0, 0.5, (5, 6, 32, 32)).astype(np.float32)
    with pytest.raises(BadInput, match=r"logits of shape \[1, 2\] for 5 input\(s\)"):
        clf.predict(x)
    clf.session = Session(lambda x: np.zeros((len(x), 3), np.float32), clf.session.info)   # a third class
    with pytest.raises(BadInput, match="one column per class"):
        clf.predict(x)
