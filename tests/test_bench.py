import json
import shutil
import pytest

from drift_edge.bench.plan import parse_threads, plan_rounds
from drift_edge.bench.schema import validate_results
from drift_edge.errors import BadInput
from cli_run import run

ARCHS = ["raw-only", "ratio-only", "concat-fusion", "drift"]


@pytest.fixture(scope="module")
def exports(tiny_exports):
    return tiny_exports


def test_parse_threads():
    assert parse_threads("1,2,4") == [1, 2, 4]
    assert parse_threads("2, 2") == [2]
    for bad in ("0", "-1", "a", "", "1,,2", "1.5"):
        with pytest.raises(BadInput):
            parse_threads(bad)


@pytest.mark.parametrize("value", ["0", "-1", "a", ""])
def test_bad_threads_exit_2_with_one_line(value, capsys, tmp_path):
    assert run("bench", "--exports", tmp_path, f"--threads={value}") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--threads" in err[0]


def test_no_exports_tells_to_export(tmp_path, capsys):
    assert run("bench", "--exports", tmp_path, "--preset", "tiny", "--threads", "1") == 2
    err = capsys.readouterr().err
    assert "drift-edge export --preset tiny" in err and "--random-init" in err


def test_plan_rounds_rotates_and_covers_every_job():
    jobs = list("abcdef")
    plan = plan_rounds(jobs, 3)
    assert [p[0] for p in plan] == ["a", "c", "e"]
    assert all(sorted(p) == jobs for p in plan)


@pytest.mark.slow
def test_random_init_eager_only_is_labelled(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert run("bench", "--exports", tmp_path, "--random-init", "--arch", "raw-only", "--threads", "1",
               "--quick", "--json", out, "--reports", "", "--no-progress") == 0
    doc = json.loads(out.read_text())
    assert [(r["runtime"], r["weights"]) for r in doc["results"]] == [("torch", "random-init")]
    assert "RANDOM-INIT" in capsys.readouterr().err


@pytest.mark.slow
def test_real_bench_tiny_1_and_2_threads(exports, tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = run("bench", "--exports", exports, "--preset", "tiny", "--arch", "drift", "--threads", "1,2",
             "--precision", "fp32,int8-static", "--quick", "--json", out, "--reports", tmp_path / "reports",
             "--no-progress")
    assert rc == 0
    doc = json.loads(out.read_text())
    assert validate_results(doc) == []
    assert (tmp_path / "reports" / "latest-bench.json").is_file()
    got = {(r["runtime"], r["precision"], r["threads"]) for r in doc["results"]}
    for t in (1, 2):
        for v in [("torch", "fp32"), ("torchscript", "fp32"), ("onnxruntime", "fp32"),
                  ("torchscript", "int8-static"), ("onnxruntime", "int8-static")]:
            assert (*v, t) in got
    for r in doc["results"]:
        assert r["status"] == "ok", r.get("error")
        assert r["min_ms"] <= r["p50_ms"] <= r["p90_ms"] <= r["p99_ms"]
        assert r["n_runs"] >= 3 and r["cv"] >= 0 and r["throughput_ips"] > 0   # the stop rule's floor
        # the thread count actually in force in the child, read back from the runtime
        assert r["threads_in_force"] == r["threads"]
        if r["runtime"] != "openvino":   # OpenVINO: one stream, INFERENCE_NUM_THREADS (read back above)
            assert r["interop_threads"] == 1
        assert r["weights"] == "random-init"
        assert r["params"] > 0 and r["gflops"] > 0 and r["gflops_per_s"] > 0 and r["peak_fraction"] > 0
        assert r["cold_start_ms"] > 0 and r["peak_rss_mb"] > 0 and r["file_bytes"] > 0
        assert r["sha256"] and r["artifact"]
        if r["runtime"] == "torch":
            assert r["speedup_vs_torch"] == 1.0
    h = doc["host"]
    assert set(h["gemm_gflops"]) == {"1", "2"} and h["gemm_threads_in_force"] == {"1": 1, "2": 2}
    for t, peaks in h["gemm_peaks"].items():   # one peak per precision benched, each from its own kernels
        assert {"fp32", "int8"} <= set(peaks) and all(p["gflops_per_s"] > 0 for p in peaks.values())
    for r in doc["results"]:
        if r["precision"].startswith("int8"):
            assert r["peak_precision"] == "int8"
    assert h["loadavg_before"] is not None and h["loadavg_after"] is not None
    assert doc["settings"]["threads"] == [1, 2]
    text = capsys.readouterr().out
    assert "vs eager" in text and "onnxruntime" in text


def test_tampered_artifact_refused(exports, tmp_path, capsys):
    copy = tmp_path / "exp"
    shutil.copytree(exports / "tiny" / "raw-only", copy / "tiny" / "raw-only")
    with open(copy / "tiny" / "raw-only" / "model.ts", "ab") as f:
        f.write(b"x")
    rc = run("bench", "--exports", copy, "--arch", "raw-only", "--runtime", "torchscript", "--precision", "fp32",
             "--threads", "1", "--quick", "--reports", "", "--no-progress")
    err = capsys.readouterr().err
    assert rc == 2 and ("sha256" in err or "modified or truncated" in err)


@pytest.mark.slow
def test_bench_exits_2_and_writes_nothing_when_every_worker_refused_its_input(exports, tmp_path, monkeypatch,
                                                                             capsys):
    # a malformed test hook makes every worker refuse after discovery (nothing is refused up front):
    # the user's to fix, as a runtime this host cannot load would be
    monkeypatch.setenv("DRIFT_EDGE_INJECT_DELAY_MS", "not-a-spec")
    rc = run("bench", "--exports", exports, "--arch", "raw-only", "--runtime", "onnxruntime", "--precision", "fp32",
             "--threads", "1", "--quick", "--reports", tmp_path / "reports", "--json", tmp_path / "b.json",
             "--no-progress")
    err = capsys.readouterr().err
    assert rc == 2 and "no variant could be measured" in err and "DRIFT_EDGE_INJECT_DELAY_MS" in err
    assert not (tmp_path / "reports").exists() and not (tmp_path / "b.json").exists()


@pytest.mark.parametrize("error,code", [("RuntimeError: the runtime crashed", 3),
                                        ("BadInput: <bytes>: ExecuTorch is not usable here", 2)])
def test_bench_exit_code_when_no_variant_could_be_measured(monkeypatch, tmp_path, capsys, error, code):
    """Every variant failed in its worker: a failure the user can fix (bad input reported by the
    worker) exits 2, any other 3 (never 1, which means a check failed)."""
    from drift_edge.bench import runner
    doc = {"host": {}, "settings": {"preset": "tiny"}, "results": [
        {"arch": "drift", "runtime": "executorch", "precision": "fp32", "threads": 1, "status": "failed-bench",
         "weights": "trained", "error": error}]}
    monkeypatch.setattr(runner, "run_bench", lambda **kw: doc)
    rc = run("bench", "--exports", tmp_path, "--reports", "", "--no-progress")
    assert rc == code and "no variant could be measured" in capsys.readouterr().err


def test_a_peak_is_never_below_the_peak_at_fewer_threads():
    from drift_edge.bench.peaks import best_peaks

    def res(fp32, int8):
        return [{"ok": True, "peaks": {"fp32": {"gflops_per_s": fp32, "kernel": "k", "n": 2048},
                                       "int8": {"gflops_per_s": int8, "kernel": "k", "n": 2048}}}]
    # the 2-thread calibration ran while the other core was busy: its int8 peak came out below 1 thread's
    peaks = best_peaks({1: res(160.0, 1600.0), 2: res(330.0, 1400.0)}, log=lambda m: None)
    assert peaks[2]["fp32"]["gflops_per_s"] == 330.0 and "from_threads" not in peaks[2]["fp32"]
    assert peaks[2]["int8"]["gflops_per_s"] == 1600.0
    assert peaks[2]["int8"]["from_threads"] == 1 and peaks[2]["int8"]["measured_gflops_per_s"] == 1400.0
    assert peaks[1]["int8"]["gflops_per_s"] == 1600.0


@pytest.mark.parametrize("shadow", ["json.py", "drift_edge/__init__.py"])
def test_children_import_nothing_from_the_working_directory(shadow, tmp_path, monkeypatch):
    """A module in the folder the user's shell is in (a stray json.py, a drift_edge/ checkout of
    another version) must not run in a bench child: `python -m` would put that folder first."""
    from drift_edge.bench.child import run_child
    marker = tmp_path / "ran"
    f = tmp_path / shadow
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(f"open({str(marker)!r}, 'w').write('imported from the working directory')\n")
    monkeypatch.chdir(tmp_path)
    res = run_child("drift_edge.bench.worker", {"runtime": "no-such-runtime"}, 1, timeout=120)
    assert not marker.exists()
    assert res.get("ok") is False and "peak_rss_mb" in res      # the real worker answered (a bad spec)


def test_a_round_that_timed_another_file_than_the_one_discovered_is_refused(tiny_exports, tmp_path):
    """An export that replaces the folder while the bench runs: the worker reports the sha256 of
    the bytes it loaded, and the round of the new file is not kept as the old variant's."""
    import hashlib

    from drift_edge.bench.discover import discover_variants
    from drift_edge.bench.runner import run_bench
    d = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    variants, _ = discover_variants(tmp_path / "exports", "tiny", ["raw-only"], ["onnxruntime"], ["fp32"])
    import onnx
    m = onnx.load(str(d / "model.onnx"))
    m.doc_string = "re-exported while the bench ran"                         # the "new export": same graph,
    onnx.save(m, str(d / "model.onnx"))                                      # other bytes
    man = json.loads((d / "manifest.json").read_text())
    new = (d / "model.onnx").read_bytes()
    for a in man["artifacts"]:
        if a["path"] == "model.onnx":
            a.update(sha256=hashlib.sha256(new).hexdigest(), bytes=len(new))
    (d / "manifest.json").write_text(json.dumps(man))
    doc = run_bench(exports=tmp_path / "exports", preset="tiny", archs=["raw-only"], runtimes=["onnxruntime"],
                    precisions=["fp32"], threads=[1], mode="quick", progress=False, gemm=False, variants=variants,
                    log=lambda *a: None)
    (r,) = doc["results"]
    assert r["status"] == "failed-bench" and "the artifact changed during the bench" in r["error"]
    assert r["p50_ms"] is None


@pytest.mark.slow   # starts a bench in a subprocess
def test_sigterm_to_bench_stops_its_workers(tiny_exports, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    if not os.path.isdir("/proc"):
        pytest.skip("reads child processes from /proc")
    cmd = [sys.executable, "-m", "drift_edge.cli", "bench", "--preset", "tiny", "--exports", str(tiny_exports),
           "--thorough", "--threads", "1", "--reports", "", "--no-progress"]
    parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def workers():     # children of the bench process running a bench module (read from /proc, untruncated)
        found = []
        for d in os.listdir("/proc"):
            try:
                ppid = int(open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()[1])
                args = open(f"/proc/{d}/cmdline").read().replace("\0", " ")
            except (OSError, ValueError, IndexError):
                continue
            if ppid == parent.pid and "drift_edge.bench" in args:
                found.append(f"{d} {args}")
        return found
    deadline = time.time() + 120
    while not workers() and time.time() < deadline and parent.poll() is None:
        time.sleep(0.2)
    pids = [int(w.split()[0]) for w in workers()]
    assert pids, "no bench worker started"
    parent.send_signal(signal.SIGTERM)
    err = parent.communicate(timeout=60)[1]
    assert parent.returncode == 128 + signal.SIGTERM and "terminated (SIGTERM)" in err
    time.sleep(0.5)
    for pid in pids:        # no orphan keeps running (or its pid was reused by something else)
        try:
            os.kill(pid, 0)
            alive = "drift_edge.bench" in open(f"/proc/{pid}/cmdline").read().replace("\0", " ")
        except (ProcessLookupError, FileNotFoundError):
            alive = False
        assert not alive


def test_two_benches_in_the_same_second_never_share_a_results_file(tmp_path):
    from drift_edge.bench.runner import save_results
    doc = {"schema_version": 1, "settings": {"preset": "tiny"}, "results": []}
    a = save_results(doc, None, tmp_path)
    b = save_results(doc, None, tmp_path)
    stamped = {p for p in a + b if "latest" not in p.name}
    assert len(stamped) == 2
