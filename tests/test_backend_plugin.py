"""A runtime added from outside: one backend module (tests/plugins/fake_backend.py), named by
``DRIFT_EDGE_BACKENDS``, is exported, validated, benched, checked and reported by the CLI, with
no file of drift-edge changed (drift_edge.catalog). Each command runs in a process of its own, as
a user's would; the bench's workers inherit the variable."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PLUGINS = Path(__file__).parent / "plugins"


def _env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(PLUGINS), *[p for p in [env.get("PYTHONPATH")] if p]])
    env["DRIFT_EDGE_BACKENDS"] = "fake_backend"
    env.update(extra)
    return env


def _cli(*args, env=None, check_rc=0) -> subprocess.CompletedProcess:
    cp = subprocess.run([sys.executable, "-m", "drift_edge.cli", *map(str, args)], env=env or _env(),
                        capture_output=True, text=True, timeout=600)
    assert cp.returncode == check_rc, f"exit {cp.returncode}\n{cp.stdout[-3000:]}\n{cp.stderr[-3000:]}"
    return cp


@pytest.mark.slow
def test_a_plugin_backend_goes_through_export_bench_check_and_report(tmp_path):
    ex = tmp_path / "exports"
    _cli("export", "--preset", "tiny", "--arch", "raw-only", "--random-init", "--formats", "onnx,fake",
         "--quantize", "none", "--out", ex, "--quiet")
    m = json.loads((ex / "tiny" / "raw-only" / "manifest.json").read_text())
    fake = next(a for a in m["artifacts"] if a["runtime"] == "fakert")
    assert fake["path"] == "model.fake" and fake["status"] == "ok" and fake["int8_mac_share"] == 0.0
    assert fake["parity"]["max_abs"] <= fake["parity"]["tolerance"]["atol"] * 10
    assert fake["fake"]["carrier"] == "onnx" and len(fake["sha256"]) == 64

    res = tmp_path / "bench.json"
    _cli("bench", "--exports", ex, "--preset", "tiny", "--arch", "raw-only", "--runtime", "fakert",
         "--precision", "fp32", "--threads", "1", "--quick", "--json", res, "--no-progress")
    rows = {r["runtime"]: r for r in json.loads(res.read_text())["results"]}
    assert rows["fakert"]["p50_ms"] > 0 and rows["fakert"]["status"] == "ok"
    assert rows["fakert"]["sha256"] == fake["sha256"]

    profile = tmp_path / "fake.toml"
    profile.write_text('name = "fake"\npreset = "tiny"\nthreads = [1]\nbatch = 1\narchs = ["raw-only"]\n'
                       'variants = ["fakert:fp32"]\n[measure]\nmode = "quick"\nrounds = 1\n'
                       '[[budgets]]\nkind = "absolute"\nname = "fakert latency"\narch = "raw-only"\n'
                       'variant = "fakert:fp32"\np50_ms = 10000.0\n')
    out = tmp_path / "check.json"
    _cli("check", "--profile", profile, "--results", res, "--exports", ex, "--json", out, "--reports", "")
    verdicts = json.loads(out.read_text())["verdicts"]
    assert any(v.get("variant") == "fakert:fp32" and v.get("verdict") == "pass" for v in verdicts), verdicts

    _cli("report", "--results", res, "--exports", ex, "--out", tmp_path / "reports", "--name", "r")
    md = (tmp_path / "reports" / "r" / "report.md").read_text()
    assert "FakeRT (ONNX Runtime under another name)" in md

    # without the plugin the same export is refused, not misread: its manifest names a runtime
    # this drift-edge does not know
    env = _env()
    env.pop("DRIFT_EDGE_BACKENDS")
    cp = _cli("bench", "--exports", ex, "--preset", "tiny", "--arch", "raw-only", "--quick", "--no-progress",
              env=env, check_rc=2)
    assert "fakert" in cp.stderr and "is not one of" in cp.stderr


def test_a_plugin_that_cannot_be_imported_is_bad_input():
    cp = _cli("models", "--preset", "tiny", env=_env(DRIFT_EDGE_BACKENDS="no_such_backend_module"), check_rc=2)
    assert "no_such_backend_module" in cp.stderr and "DRIFT_EDGE_BACKENDS" in cp.stderr


def test_a_broken_plugin_is_refused_every_time_and_never_loaded_for_a_built_in(monkeypatch):
    """In one process: asked twice, a plugin that cannot be imported is BadInput twice (never
    silently dropped); a built-in runtime, a built-in suffix and a manifest record of one are
    answered without looking for plugins at all (the deploy path of a built-in imports none)."""
    from drift_edge import catalog
    from drift_edge.errors import BadInput
    from drift_edge.records import record_problems
    monkeypatch.setattr(catalog, "_FAILED", {})
    monkeypatch.setenv("DRIFT_EDGE_BACKENDS", "no_such_backend_module_2")
    for _ in range(2):
        with pytest.raises(BadInput, match="no_such_backend_module_2"):
            catalog.runtimes()
    assert catalog.info("onnxruntime").label == "ONNX Runtime"
    assert catalog.is_artifact_runtime("openvino") and not catalog.is_artifact_runtime("torch")
    assert catalog.suffix_runtime(".onnx")[".onnx"] == "onnxruntime"
    assert record_problems({"path": "model.onnx", "runtime": "onnxruntime", "precision": "fp32", "status": "failed"},
                           "r") == []
