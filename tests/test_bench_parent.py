"""The bench's parent side with its workers replaced by a fake (no timing, no numerics of this CPU):
what it reports of rounds it drops, which runtimes it refuses before starting any worker, and which
records may raise the host's peak. Issue #36."""
from __future__ import annotations

import copy
import hashlib
import json
import shutil

import pytest

from cli_run import run
from drift_edge.bench import child, peaks
from drift_edge.bench.schema import BenchRecord, validate_results
from drift_edge.trust import KEY_ENV

CALIBRATED = 100.0       # GFLOP/s of every precision in the fake calibration


class FakeWorkers:
    """``child.run_child`` without processes: the GEMM calibration says :data:`CALIBRATED`, a
    worker returns ``p50[(runtime, precision)]`` ms (1 ms where not given) for the bytes its
    manifest names, or what ``rounds[(runtime, precision)][k]`` says for its k-th round."""

    def __init__(self, p50=None, rounds=None):
        self.p50, self.rounds, self.calls = p50 or {}, rounds or {}, []

    def __call__(self, module, spec, threads, timeout):
        self.calls.append((module, spec.get("runtime"), spec.get("precision")))
        if module.endswith("gemm"):
            pk = {"gflops_per_s": CALIBRATED, "kernel": "fake", "n": 1024}
            return {"ok": True, "peaks": {p: dict(pk) for p in ("fp32", "int8", "bf16")}, "threads_in_force": threads,
                    "seconds": 0.1}
        key = (spec["runtime"], spec["precision"])
        k = sum(1 for c in self.calls if c[1:] == key) - 1
        m = json.loads(open(spec["manifest"]).read())
        sha = m["checkpoint"]["sha256"] if key == ("torch", "fp32") else next(
            a["sha256"] for a in m["artifacts"] if (a["runtime"], a["precision"]) == key)
        res = {"ok": True, "runtime": key[0], "precision": key[1], "arch": spec["arch"], "threads_in_force": threads,
               "verified": True, "sha256": sha, "load_ms": 1.0, "cold_start_ms": 2.0, "stopped_by": "min_reached",
               "samples_ms": [self.p50.get(key, 1.0)] * 5}
        override = self.rounds.get(key, {}).get(k)
        return res if override is None else {**res, **override}


@pytest.fixture(autouse=True)
def _no_peaks_from_earlier_tests(monkeypatch):
    """Each test calibrates through its fake workers: GEMM peaks are cached per process, and a real
    calibration by an earlier test in this worker would stand in for the fake one."""
    monkeypatch.setattr(peaks, "_GEMM_CACHE", {})


@pytest.fixture
def exports(tiny_exports, tmp_path):
    out = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", out / "tiny" / "raw-only")
    return out


def bench(exports, tmp_path, *extra):
    return run("bench", "--exports", exports, "--arch", "raw-only", "--threads", "1", "--quick", "--no-progress",
               "--reports", "", "--json", tmp_path / "b.json", *extra)


# ------------------------------------------------------------------------------------ dropped rounds
@pytest.mark.parametrize("override,why", [
    ({"ok": False, "error": "worker exited -9: Killed"}, "worker exited -9: Killed"),
    ({"sha256": "0" * 64}, "the artifact changed during the bench")])
def test_dropped_rounds_are_counted_with_their_reason(exports, tmp_path, monkeypatch, capsys, override, why):
    fake = FakeWorkers(rounds={("onnxruntime", "fp32"): {1: override}})
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(exports, tmp_path, "--runtime", "onnxruntime", "--precision", "fp32", "--rounds", "3") == 0
    doc = json.loads((tmp_path / "b.json").read_text())
    (r,) = doc["results"]
    assert r["rounds"] == 2 and r["rounds_dropped"] == 1
    assert len(r["rounds_dropped_why"]) == 1 and r["rounds_dropped_why"][0].startswith(f"round 2: {why}")
    assert validate_results(doc) == []
    out = capsys.readouterr().out
    assert f"dropped 1 of 3 rounds of raw-only onnxruntime:fp32 @1: round 2: {why}" in out


def test_a_bench_that_dropped_nothing_says_nothing(exports, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(child, "run_child", FakeWorkers())
    assert bench(exports, tmp_path, "--runtime", "onnxruntime", "--precision", "fp32", "--rounds", "2") == 0
    (r,) = json.loads((tmp_path / "b.json").read_text())["results"]
    assert r["rounds"] == 2 and r["rounds_dropped"] == 0 and r["rounds_dropped_why"] == []
    assert not [line for line in capsys.readouterr().out.splitlines() if line.startswith("dropped ")]


def test_results_written_before_the_count_still_load(exports, tmp_path, monkeypatch):
    monkeypatch.setattr(child, "run_child", FakeWorkers())
    assert bench(exports, tmp_path, "--runtime", "onnxruntime", "--precision", "fp32") == 0
    doc = json.loads((tmp_path / "b.json").read_text())
    old = copy.deepcopy(doc)
    for r in old["results"]:
        del r["rounds_dropped"], r["rounds_dropped_why"]
    assert validate_results(old) == []
    rec = BenchRecord.from_dict(old["results"][0])
    assert rec.rounds_dropped == 0 and rec.rounds_dropped_why == []
    bad = copy.deepcopy(doc)
    bad["results"][0].update(rounds_dropped=-1, rounds_dropped_why="round 1")
    errs = validate_results(bad)
    assert any("rounds_dropped must be an integer >= 0" in e for e in errs)
    assert any("rounds_dropped_why must be a list of strings" in e for e in errs)


# ------------------------------------------------------------------------ a runtime this host lacks
@pytest.fixture
def pte_export(exports, monkeypatch):
    """The export with a .pte listed and hashed in its manifest, on a host whose ExecuTorch
    runtime cannot be used (simulated, whatever is installed)."""
    from drift_edge.backends.executorch import availability
    folder = exports / "tiny" / "raw-only"
    data = b"a .pte made on a host with the executorch extra"
    (folder / "model.pte").write_bytes(data)
    m = json.loads((folder / "manifest.json").read_text())
    m["artifacts"].append({"path": "model.pte", "runtime": "executorch", "precision": "fp32", "status": "ok",
                           "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)})
    (folder / "manifest.json").write_text(json.dumps(m))
    monkeypatch.setattr(availability, "runtime_available",
                        lambda: (False, f"simulated: no ExecuTorch runtime; {availability.INSTALL_HINT}"))
    return exports


def test_a_pte_bench_without_executorch_exits_2_before_any_worker(pte_export, tmp_path, monkeypatch, capsys):
    fake = FakeWorkers()
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(pte_export, tmp_path, "--runtime", "executorch", "--reports", tmp_path / "reports") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot bench executorch" in err[0] and "drift-edge[executorch]" in err[0]
    assert fake.calls == []                                   # no worker, not even the GEMM calibration
    assert not (tmp_path / "b.json").exists() and not (tmp_path / "reports").exists()


def test_a_pte_profile_without_executorch_exits_2_before_any_worker(pte_export, tmp_path, monkeypatch, capsys):
    fake = FakeWorkers()
    monkeypatch.setattr(child, "run_child", fake)
    assert run("profile", "--exports", pte_export, "--arch", "raw-only", "--runtime", "executorch", "--threads", "1",
               "--no-progress", "--reports", tmp_path / "reports", "--json", tmp_path / "p.json") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot profile executorch" in err[0] and "drift-edge[executorch]" in err[0]
    assert fake.calls == []
    assert not (tmp_path / "p.json").exists() and not (tmp_path / "reports").exists()


def test_all_runtimes_bench_the_others_and_skip_the_pte(pte_export, tmp_path, monkeypatch, capsys):
    fake = FakeWorkers()
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(pte_export, tmp_path, "--precision", "fp32") == 0
    assert not [c for c in fake.calls if c[1] == "executorch"]
    doc = json.loads((tmp_path / "b.json").read_text())
    assert "executorch" not in {r["runtime"] for r in doc["results"]} and "onnxruntime" in {r["runtime"] for r in doc["results"]}
    (s,) = [s for s in doc["skipped"] if s["runtime"] == "executorch"]
    assert s["status"] == "skipped" and "simulated: no ExecuTorch runtime" in s["reason"]
    assert "skipped raw-only executorch:fp32" in capsys.readouterr().err


# ---------------------------------------------------------------------------------- the host's peak
def fraction(doc, runtime):
    return next(r["peak_fraction"] for r in doc["results"] if r["runtime"] == runtime)


def test_unsigned_code_under_trust_code_never_raises_the_peak(exports, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(KEY_ENV, str(tmp_path / "another-installation" / "export.key"))   # its signatures: not ours
    fake = FakeWorkers(p50={("torchscript", "fp32"): 1e-4})   # far more GFLOP/s than any GEMM: less work than claimed
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(exports, tmp_path, "--runtime", "torchscript,onnxruntime", "--precision", "fp32", "--trust-code") == 0
    doc = json.loads((tmp_path / "b.json").read_text())
    assert doc["host"]["gemm_peaks"]["1"]["fp32"]["gflops_per_s"] == CALIBRATED
    assert doc["host"]["gemm_peaks"]["1"]["fp32"]["kernel"] == "fake"
    ts = next(r for r in doc["results"] if r["runtime"] == "torchscript")
    ort = next(r for r in doc["results"] if r["runtime"] == "onnxruntime")
    assert fraction(doc, "torchscript") == 1.0                # capped, never above 1
    assert fraction(doc, "onnxruntime") == pytest.approx(ort["gflops_per_s"] / CALIBRATED, rel=1e-3)
    assert ts["gflops_per_s"] > CALIBRATED
    assert "the peak stays" in capsys.readouterr().err


def test_a_graph_above_the_calibration_still_raises_the_peak(exports, tmp_path, monkeypatch):
    fake = FakeWorkers(p50={("onnxruntime", "fp32"): 1e-4})
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(exports, tmp_path, "--runtime", "onnxruntime,torch", "--precision", "fp32") == 0
    doc = json.loads((tmp_path / "b.json").read_text())
    peak = doc["host"]["gemm_peaks"]["1"]["fp32"]
    assert peak["gflops_per_s"] > CALIBRATED and peak["measured_gflops_per_s"] == CALIBRATED
    assert fraction(doc, "onnxruntime") == 1.0 and fraction(doc, "torch") < 1.0


def test_code_signed_here_may_raise_the_peak(exports, tmp_path, monkeypatch):
    fake = FakeWorkers(p50={("torchscript", "fp32"): 1e-4})
    monkeypatch.setattr(child, "run_child", fake)
    assert bench(exports, tmp_path, "--runtime", "torchscript", "--precision", "fp32") == 0
    peak = json.loads((tmp_path / "b.json").read_text())["host"]["gemm_peaks"]["1"]["fp32"]
    assert peak["gflops_per_s"] > CALIBRATED and "above calibration" in peak["kernel"]
