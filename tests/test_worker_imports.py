"""What a bench worker and the deploy loader import: a rule, not a timing.

A worker (``drift_edge.bench.worker``) for an ONNX Runtime artifact imports neither torch nor any
library it does not run (onnx, onnxscript, nncf, openvino, fvcore, matplotlib, ...), and one for
an OpenVINO artifact imports no torch: every such import is seconds of a bench's wall time per
(variant, thread count), and a deploy host may not have them. Each case runs in a fresh
subprocess, as the bench does, and reports the modules it ended with.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: top-level packages an ONNX Runtime worker or deploy process must not import
NOT_FOR_ORT = ("torch", "torchao", "torchvision", "onnx", "onnxscript", "nncf", "openvino", "fvcore", "matplotlib",
               "executorch", "safetensors", "scipy", "sympy", "tqdm")
#: ... and an OpenVINO one (openvino itself is what it runs)
NOT_FOR_OV = tuple(m for m in NOT_FOR_ORT if m != "openvino") + ("onnxruntime",)
#: drift-edge's own build-side packages: never on the deploy path
NOT_OURS = ("drift_edge.models", "drift_edge.export", "drift_edge.quantize", "drift_edge.train",
            "drift_edge.training", "drift_edge.checkpoint", "drift_edge.bench.runner")

_CHILD = """
import json, sys
sys.path.insert(0, {repo!r})
{body}
mods = sorted(sys.modules)
print("@@MODULES " + json.dumps(mods))
"""

_WORKER = """
from drift_edge.bench import worker
code = worker.main(["--spec", {spec!r}])
"""

_LOAD = """
import numpy as np
from drift_edge.runtime import load
clf = load({manifest!r}, runtime={runtime!r}, precision={precision!r}, threads=1, allow_failed=True)
p = clf.predict(np.full(clf.metadata["input"]["shape"][1:], 0.2, np.float32))
assert abs(float(p.probabilities.sum()) - 1) < 1e-4
"""


def _child(body: str) -> tuple[list[str], str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["OMP_NUM_THREADS"] = "1"
    out = subprocess.run([sys.executable, "-c", _CHILD.format(repo=str(REPO), body=body)], cwd=str(REPO), env=env,
                         capture_output=True, text=True, timeout=300)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("@@MODULES ")), None)
    assert out.returncode == 0 and line, out.stdout[-2000:] + out.stderr[-2000:]
    return json.loads(line[len("@@MODULES "):]), out.stdout


def _imported(mods: list[str], names) -> list[str]:
    """Which of ``names`` (a package: itself or any submodule) are among ``mods``."""
    return sorted(n for n in names if any(m == n or m.startswith(n + ".") for m in mods))


def _manifest(tiny_exports, runtime: str, precision: str) -> Path:
    manifest = tiny_exports / "tiny" / "drift" / "manifest.json"
    recs = json.loads(manifest.read_text())["artifacts"]
    if not any(r["runtime"] == runtime and r["precision"] == precision and r.get("status") == "ok" for r in recs):
        pytest.skip(f"no {runtime}:{precision} artifact in the tiny export (runtime not installed here?)")
    return manifest


def _spec(manifest: Path, runtime: str, precision: str) -> str:
    from drift_edge.bench.stats import get_mode
    shape = json.loads(manifest.read_text())["input"]["shape"]
    rule = get_mode("quick")[0].with_overrides(min_s=0.01, warmup_s=0.0, max_s=0.2)
    from drift_edge.bench.rounds import RoundSpec
    return json.dumps(RoundSpec(runtime=runtime, precision=precision, arch="drift", preset="tiny",
                                manifest=str(manifest), threads=1, input_shape=(1, *shape[1:]),
                                rule=rule.to_dict()).to_dict())


@pytest.mark.slow
@pytest.mark.parametrize("runtime,precision,forbidden", [
    ("onnxruntime", "fp32", NOT_FOR_ORT), ("onnxruntime", "int8-static", NOT_FOR_ORT),
    ("openvino", "fp32", NOT_FOR_OV), ("openvino", "int8-static", NOT_FOR_OV)])
def test_a_worker_imports_only_what_it_runs(tiny_exports, runtime, precision, forbidden):
    manifest = _manifest(tiny_exports, runtime, precision)
    mods, stdout = _child(_WORKER.format(spec=_spec(manifest, runtime, precision)))
    from drift_edge.bench.worker import MARK
    res = json.loads(next(ln for ln in stdout.splitlines() if ln.startswith(MARK))[len(MARK):])
    assert res["ok"], res
    assert res["runtime"] == runtime and res["verified"] is True and res["samples_ms"]
    assert _imported(mods, forbidden) == []
    assert _imported(mods, NOT_OURS) == []
    assert runtime in {m.split(".")[0] for m in mods}          # it did run the runtime it names


@pytest.mark.slow
@pytest.mark.parametrize("runtime,precision,forbidden", [
    ("onnxruntime", "int8-static", NOT_FOR_ORT), ("openvino", "int8-static", NOT_FOR_OV)])
def test_the_deploy_loader_imports_only_what_it_runs(tiny_exports, runtime, precision, forbidden):
    """What the worker's cold start measures: ``runtime.load`` + ``predict`` in a bare process."""
    manifest = _manifest(tiny_exports, runtime, precision)
    mods, _ = _child(_LOAD.format(manifest=str(manifest), runtime=runtime, precision=precision))
    assert _imported(mods, forbidden) == []
    assert _imported(mods, NOT_OURS) == []


def test_host_info_imports_no_runtime():
    """A results file's host block (CPU, ISA, library versions) costs no runtime import."""
    mods, stdout = _child("from drift_edge.hostinfo import host_info\nprint('@@HOST ' + json.dumps(host_info()))")
    host = json.loads(next(ln for ln in stdout.splitlines() if ln.startswith("@@HOST "))[len("@@HOST "):])
    assert host["versions"]["python"] and "numpy" in host["versions"]
    assert _imported(mods, NOT_FOR_ORT + ("onnxruntime", "numpy")) == []
    assert _imported(mods, NOT_OURS) == []


def test_library_versions_are_the_imported_ones():
    import numpy
    import torch

    from drift_edge.checkpoint import library_versions as from_checkpoint
    from drift_edge.hostinfo import library_versions
    v = library_versions()
    assert v["torch"] == torch.__version__ and v["numpy"] == numpy.__version__
    assert from_checkpoint() == v


def test_telemetry_version_needs_no_metadata_import():
    """disable_telemetry() runs first in every worker: reading openvino-telemetry's version must
    not import it, nor importlib.metadata (tens of ms) where it is installed from a wheel."""
    body = ("from drift_edge import telemetry\n"
            "out = telemetry.disable_telemetry()\n"
            "print('@@TEL ' + json.dumps(out['openvino_telemetry']))")
    mods, stdout = _child(body)
    got = json.loads(next(ln for ln in stdout.splitlines() if ln.startswith("@@TEL "))[len("@@TEL "):])
    from importlib.metadata import PackageNotFoundError, version
    try:
        want = version("openvino-telemetry")
    except PackageNotFoundError:
        want = None
    assert got == want
    assert _imported(mods, ("openvino_telemetry", "openvino", "nncf", "onnxruntime")) == []
    if want is None or _wheel_installed("openvino_telemetry"):
        assert "importlib.metadata" not in mods


def _wheel_installed(pkg: str) -> bool:
    import importlib.util
    spec = importlib.util.find_spec(pkg)
    return spec is not None and any(
        n.startswith(pkg + "-") and n.endswith(".dist-info")
        for where in spec.submodule_search_locations or () for n in os.listdir(Path(where).parent))
