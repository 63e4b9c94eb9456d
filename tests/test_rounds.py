"""A bench round (drift_edge.bench.rounds): the worker's JSON line as a frozen record. What the
parent cannot stand behind (a crashed, hostile or older worker's line) is a failed round with its
reason, never a traceback and never a latency."""
from __future__ import annotations

import dataclasses
import json
import os

import pytest

from drift_edge.bench.rounds import Round

GOOD = {"ok": True, "runtime": "onnxruntime", "precision": "fp32", "arch": "drift", "threads_requested": 2,
        "threads_in_force": 2, "interop_threads": 1, "spinning": True, "providers": ["CPUExecutionProvider"],
        "execution_precision": "fp32", "verified": True, "artifact": "/x/model.onnx", "sha256": "ab" * 32,
        "weights": "trained", "import_ms": 80.0, "load_ms": 12.5, "first_ms": 3.0, "cold_start_ms": 15.5,
        "samples_ms": [2.0, 2.1, 1.9], "bare_samples_ms": [1.8, 1.9], "wrapper_samples_ms": [0.05],
        "warmup_runs": 3, "stopped_by": "min_s", "peak_rss_mb": 210.0, "injected_delay_ms": None,
        "affinity": [0, 1], "pinned": False, "env": {"OMP_NUM_THREADS": "2"}, "pid": 123}


def test_a_good_line_reads_and_writes_back_as_it_came():
    r = Round.parse(json.loads(json.dumps(GOOD)))
    assert r.ok and r.samples_ms == (2.0, 2.1, 1.9) and r.threads_in_force == 2 and r.sha256 == "ab" * 32
    assert r.info["providers"] == ["CPUExecutionProvider"] and r.info["pid"] == 123
    assert r.to_dict() == GOOD
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.ok = False


@pytest.mark.parametrize("change,why", [
    ({"samples_ms": []}, "samples_ms is empty"),
    ({"samples_ms": "fast"}, "samples_ms is not a list"),
    ({"samples_ms": [1.0, float("nan")]}, "samples_ms is not a list"),
    ({"samples_ms": [1.0, -2.0]}, "samples_ms is not a list"),
    ({"bare_samples_ms": [True]}, "bare_samples_ms is not a list"),
    ({"load_ms": None}, "load_ms is None"),
    ({"cold_start_ms": "1"}, "cold_start_ms is '1'"),
])
def test_a_malformed_line_is_a_failed_round_saying_why(change, why):
    r = Round.parse({**GOOD, **change})
    assert not r.ok and r.samples_ms == () and "malformed" in r.error and why in r.error


@pytest.mark.parametrize("doc,why", [
    ([1, 2], "not an object (list)"),
    ({"ok": False, "error": "BadInput: no such artifact", "peak_rss_mb": 99.0}, "BadInput: no such artifact"),
    ({"ok": False}, "reported no result"),
])
def test_a_failed_or_foreign_line_is_a_failed_round(doc, why):
    r = Round.parse(doc)
    assert not r.ok and why in r.error
    if isinstance(doc, dict) and doc.get("peak_rss_mb"):
        assert r.peak_rss_mb == 99.0


def test_a_refused_round_keeps_what_it_measured_but_is_not_kept():
    r = Round.parse(GOOD).refused("the artifact changed during the bench")
    assert not r.ok and r.error == "the artifact changed during the bench" and r.samples_ms


# ------------------------------------------------------------------ what the parent asks, what a session says
def _spec(**kw):
    from drift_edge.bench.stats import get_mode
    from drift_edge.bench.rounds import RoundSpec
    base = dict(runtime="torch", precision="fp32", arch="raw-only", preset="tiny", random_init=True, threads=1,
                input_shape=(1, 6, 32, 32), rule=get_mode("quick")[0].to_dict())
    return RoundSpec(**{**base, **kw})


def test_a_round_spec_crosses_the_process_boundary_unchanged():
    from drift_edge.bench.rounds import RoundSpec
    spec = _spec(manifest="/x/manifest.json", random_init=False, pin=True, spin=False)
    line = json.dumps(spec.to_dict())
    back = RoundSpec.from_dict(json.loads(line))
    assert back == spec and back.to_dict() == spec.to_dict() and back.input_shape == (1, 6, 32, 32)
    assert set(spec.to_dict()) == {f.name for f in dataclasses.fields(RoundSpec)}
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.threads = 2
    with pytest.raises(TypeError):
        spec.rule["min_runs"] = 1          # the rule it carries is read-only too


@pytest.mark.parametrize("doc,why", [
    ({"runtime": "no-such-runtime"}, "missing precision, arch, threads, input_shape, rule"),
    ("not a spec", "not an object"),
])
def test_a_spec_that_is_not_one_is_refused_naming_what_is_wrong(doc, why):
    from drift_edge.bench.rounds import RoundSpec
    from drift_edge.errors import BadInput
    with pytest.raises(BadInput, match=why):
        RoundSpec.from_dict(doc)
    with pytest.raises(BadInput, match="unknown runs"):
        RoundSpec.from_dict({**_spec().to_dict(), "runs": 3})
    with pytest.raises(BadInput, match="threads"):
        _spec(threads=0)
    with pytest.raises(BadInput, match="manifest"):
        _spec(random_init=False)


def test_session_info_is_what_the_session_said_frozen():
    from drift_edge.bench.rounds import SessionInfo
    said = {"runtime": "onnxruntime", "embedded_metadata": "{...}", "threads_requested": 2, "threads_in_force": 2,
            "interop_threads": 1, "execution_precision": "fp32", "spinning": True,
            "providers": ["CPUExecutionProvider"], "input_shape": ["N", 10, 16, 16]}
    si = SessionInfo.of(said)
    assert si.threads_in_force == 2 and si.execution_precision == "fp32" and si.reported["spinning"] is True
    said["threads_in_force"] = 8
    said["providers"].append("changed later")                 # the session's own dict moves on; the info does not
    assert si.threads_in_force == 2 and si.reported["providers"] == ("CPUExecutionProvider",)
    assert si.to_dict() == {"threads_requested": 2, "threads_in_force": 2, "interop_threads": 1,
                            "execution_precision": "fp32", "spinning": True, "providers": ["CPUExecutionProvider"],
                            "input_shape": ["N", 10, 16, 16]}
    with pytest.raises(dataclasses.FrozenInstanceError):
        si.threads_in_force = 1


def test_the_worker_returns_a_round_whose_line_parses_back(monkeypatch):
    """``worker.run`` times a spec and returns the :class:`Round` its line is (random-init eager
    torch: no export needed); what it prints reads back as the same round."""
    import torch

    from drift_edge.bench import worker
    for k in worker.THREAD_ENV:
        monkeypatch.setenv(k, os.environ.get(k, "1"))
    before = torch.get_num_threads()
    try:
        rule = dict(_spec().rule, min_runs=2, min_s=0.0, warmup_runs=1, warmup_s=0.0, max_s=0.5)
        r = worker.run(_spec(rule=rule))
    finally:
        torch.set_num_threads(before)
    assert isinstance(r, Round) and r.ok and r.runtime == "torch" and r.threads_requested == 1
    assert r.samples_ms and r.threads_in_force == 1 and r.info["pinned"] is False
    assert Round.parse(json.loads(json.dumps(r.to_dict()))).to_dict() == r.to_dict()
