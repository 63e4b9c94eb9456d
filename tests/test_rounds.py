"""A bench round (drift_edge.bench.rounds): the worker's JSON line as a frozen record. What the
parent cannot stand behind (a crashed, hostile or older worker's line) is a failed round with its
reason, never a traceback and never a latency."""
from __future__ import annotations

import dataclasses
import json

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
