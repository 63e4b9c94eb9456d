"""One backend per runtime behind one protocol: every runtime an artifact can name has one, the
registry imports a backend only when asked, and the deploy path of ONNX Runtime stays free of torch."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from drift_edge import backends
from drift_edge.artifacts import PRECISIONS, RUNTIMES, Artifact
from drift_edge.errors import BadInput

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("runtime", [*RUNTIMES, "torch"])
def test_every_runtime_an_artifact_names_has_a_backend(runtime):
    b = backends.get(runtime)
    assert b.RUNTIME == runtime and callable(b.open_artifact)
    assert b.PRECISIONS and set(b.PRECISIONS) <= set(PRECISIONS)
    assert set(backends.runtimes()) == {*RUNTIMES, "torch"}


def test_a_name_is_registered_once_and_an_unknown_runtime_is_bad_input(tmp_path):
    with pytest.raises(ValueError, match="already registered"):
        backends.register("onnxruntime", "somewhere.else")
    with pytest.raises(BadInput, match="tflite"):
        backends.get("tflite")
    art = Artifact(path=tmp_path / "m.tflite", runtime="tflite", precision="fp32", verified=False)
    with pytest.raises(BadInput, match="cannot be loaded"):
        backends.open_session(art)


@pytest.mark.parametrize("threads", [0, -1, True, 2.0, 10_000])
def test_a_bad_thread_count_is_refused_before_any_runtime_is_touched(tmp_path, threads):
    art = Artifact(path=tmp_path / "missing.onnx", runtime="onnxruntime", precision="fp32", verified=False)
    with pytest.raises(BadInput, match="threads"):
        backends.open_session(art, threads=threads)


def _imported_after(code: str) -> list[str]:
    code += "; print(sorted(m for m in ('openvino', 'nncf', 'torch', 'onnxruntime') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", "import sys; " + code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def test_the_registry_imports_a_runtime_only_when_asked():
    assert _imported_after("import drift_edge.backends, drift_edge.runtime") == []
    assert "torch" not in _imported_after("from drift_edge.backends import get; get('onnxruntime').session_options(1)")
