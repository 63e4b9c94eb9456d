"""What tests build their inputs with: bench results from the real record type
(drift_edge.bench.schema.BenchRecord, so a field the bench adds or renames reaches every test),
results documents around them, and copies of an export with records added. Test files import
these helpers (and tests/cli_run.py), never another test file."""
from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from drift_edge.bench.schema import BenchRecord


def one_error_line(capsys) -> str:
    """The one non-empty line a command wrote on stderr (asserted to be one)."""
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    return err[0]


# ------------------------------------------------------------------------------ bench results
def bench_record(*, arch: str = "drift", runtime: str = "onnxruntime", precision: str = "fp32", preset: str = "tiny",
                 threads: int = 1, batch: int = 1, p50_ms: float = 1.0, **fields) -> dict:
    """One bench result as a results file holds it: a :class:`BenchRecord` (its defaults for every
    field not given; p90 1.2 x p50, 20 runs, cv 0.02 unless given) written by its ``to_dict``."""
    fields.setdefault("p90_ms", round(1.2 * p50_ms, 6))
    fields.setdefault("n_runs", 20)
    fields.setdefault("cv", 0.02)
    return BenchRecord(arch=arch, preset=preset, runtime=runtime, precision=precision, threads=threads, batch=batch,
                       p50_ms=p50_ms, **fields).to_dict()


def host_record(**fields) -> dict:
    """A plausible host record of a 2-core AVX2 machine (``fields`` replace or add keys)."""
    import torch
    host = {"hostname": "box", "cpu_model": "Test CPU", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
            "isa": {"avx2": True}, "versions": {"torch": torch.__version__}, "gemm_gflops": {"1": 50.0}}
    host.update(fields)
    return host


def bench_doc(results: list[dict], *, host: dict | None = None, settings: dict | None = None) -> dict:
    """A bench results document around ``results``."""
    return {"schema_version": 1, "host": host if host is not None else host_record(),
            "settings": settings if settings is not None else {"mode": "quick", "rounds": 1, "batch": 1, "threads": [1]},
            "results": results}


def bench_for(exports: Path, arch: str = "drift") -> dict:
    """A bench document of plausible made-up latencies (fp32 1 ms, int8 0.6 ms, 1 thread) over the
    ONNX Runtime and OpenVINO artifacts of ``exports``/tiny/``arch`` (a report is tested, not the bench)."""
    man = json.loads((exports / "tiny" / arch / "manifest.json").read_text())
    results = [bench_record(arch=arch, runtime=a["runtime"], precision=a["precision"],
                            p50_ms=1.0 if a["precision"] == "fp32" else 0.6, status=a["status"], weights=man["weights"],
                            artifact=str(exports / "tiny" / arch / a["path"]), file_bytes=a["bytes"], peak_rss_mb=100.0)
               for a in man["artifacts"] if a["runtime"] in ("onnxruntime", "openvino") and a.get("sha256")]
    return bench_doc(results)


# ------------------------------------------------------------------------------ export copies
def with_pte(tiny_exports: Path, tmp_path: Path) -> Path:
    """A copy of the tiny DRIFT export with an int8 .pte record (its bytes stand in for a real
    .pte: a report reads the manifest, it runs nothing)."""
    exports = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "drift", exports / "tiny" / "drift")
    folder = exports / "tiny" / "drift"
    data = b"PTE stand-in"
    (folder / "model.int8-static.pte").write_bytes(data)
    man = json.loads((folder / "manifest.json").read_text())
    man["artifacts"].append({"path": "model.int8-static.pte", "runtime": "executorch", "precision": "int8-static",
                             "status": "ok", "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
                             "accuracy_delta": -0.0025, "int8_mac_share": 1.0})
    (folder / "manifest.json").write_text(json.dumps(man))
    return exports


# ------------------------------------------------------------------------------ report inputs
#: the architectures, variants and thread counts of :func:`report_bench_doc`
REPORT_ARCHS = ("raw-only", "drift")
REPORT_THREADS = (1, 2)
#: a made-up but plausible latency per variant (ms, 1 thread) and architecture factor, all distinct
BASE_MS = {("torch", "fp32"): 2.0, ("torchscript", "fp32"): 1.7, ("onnxruntime", "fp32"): 1.1,
           ("torchscript", "int8-static"): 1.3, ("onnxruntime", "int8-static"): 0.7}
ARCH_FACTOR = {"raw-only": 1.0, "ratio-only": 1.1, "concat-fusion": 1.9, "drift": 2.3}


def report_bench_doc(exports: Path, archs=REPORT_ARCHS, hostname: str = "report-box") -> dict:
    """A bench results document over the given exports with known latencies (:data:`BASE_MS` x
    :data:`ARCH_FACTOR`, faster with threads; drift onnxruntime int8 at 2 threads noisy): what a
    report is given, without timing anything."""
    results = []
    for arch in archs:
        man = json.loads((exports / "tiny" / arch / "manifest.json").read_text())
        recs = {(a["runtime"], a["precision"]): a for a in man["artifacts"]}
        for (rt, pr), base in BASE_MS.items():
            art = recs.get((rt, pr), {})
            for t in REPORT_THREADS:
                p50 = round(base * ARCH_FACTOR[arch] / (1.0 + 0.6 * (t - 1)), 4)
                noisy = (arch, rt, pr, t) == ("drift", "onnxruntime", "int8-static", 2)
                results.append(bench_record(arch=arch, runtime=rt, precision=pr, threads=t, p50_ms=p50,
                                            p90_ms=round(1.2 * p50, 4), n_runs=50, cv=0.2 if noisy else 0.02,
                                            noisy=noisy, status=art.get("status", "ok"), weights=man["weights"],
                                            artifact=str(exports / "tiny" / arch / art["path"]) if art else None,
                                            file_bytes=art.get("bytes"), peak_rss_mb=150.0))
    host = host_record(hostname=hostname, cpu_model="Test CPU (2 cores)", loadavg_before=[0.1, 0.1, 0.1],
                       loadavg_after=[0.2, 0.1, 0.1], gemm_gflops={"1": 50.0, "2": 95.0})
    return bench_doc(results, host=host, settings={"mode": "quick", "rounds": 1, "batch": 1,
                                                    "threads": list(REPORT_THREADS)})


# ------------------------------------------------------------------------------ check inputs
def record(**fields) -> dict:
    """A complete 2-thread DRIFT ONNX Runtime fp32 result (4 ms, 3 rounds) with ``fields`` changed."""
    base = dict(threads=2, p50_ms=4.0, p90_ms=4.4, p99_ms=4.6, mean_ms=4.1, std_ms=0.1, min_ms=3.9, cv=0.02, n_runs=60,
                throughput_ips=250.0, peak_rss_mb=60.0, cold_start_ms=10.0, file_bytes=1000, params=200000,
                gflops=0.011, gflops_per_s=5.5, peak_fraction=0.1, artifact="model.onnx",
                round_p50_ms=[4.0, 4.0, 4.0], round_p90_ms=[4.4, 4.4, 4.4])
    identity = {k: fields.pop(k) for k in ("arch", "runtime", "precision", "preset", "threads", "batch", "p50_ms")
                if k in fields}
    base.update(identity)
    r = bench_record(**base)
    r.update(fields)            # as given, even what a BenchRecord would refuse (hostile inputs)
    return r


def results_doc(*records) -> dict:
    """A results document of ``records`` (default: :func:`record`'s fp32 and its int8-static at 1.6 ms)."""
    host = host_record(cpu_model="test cpu", isa={}, versions={}, loadavg_before=[0, 0, 0], loadavg_after=[0, 0, 0],
                       gemm_gflops={"2": 80.0}, gemm_unit_ms={"2": 25.0})
    del host["cores_usable"]
    return bench_doc(list(records) or [record(), record(precision="int8-static", p50_ms=1.6, accuracy_delta=-0.005,
                                                        round_p50_ms=[1.6, 1.6, 1.6], round_p90_ms=[1.8, 1.8, 1.8])],
                     host=host, settings={"preset": "tiny"})


def paired_retention(n11: int, b: int, c: int, n00: int) -> dict:
    """A trained record's retention as an export writes it (the fields check reads: the table)."""
    n = n11 + b + c + n00
    return {"n": n, "both_right": n11, "b": b, "c": c, "both_wrong": n00, "accuracy": (n11 + c) / n,
            "reference_accuracy": (n11 + b) / n, "drop_pts": 100 * (b - c) / n, "top1_agreement": 0.99,
            "kl_mean": 1e-4, "logit_cosine": 0.999, "verdict": None, "tolerance_pts": None}


def measured_retention(delta: float, n: int = 2000) -> dict:
    """What check measures for an int8 variant whose accuracy moved by ``delta`` (a fraction): the
    paired table on ``n`` held-out samples (b - c = the samples lost)."""
    lost = round(-delta * n)
    b, c = max(lost, 0), max(-lost, 0)
    return paired_retention(n - 100 - b - c, b, c, 100)


def rounds_record(runtime: str, precision: str, rounds50, rounds90=None, arch: str = "drift", threads: int = 2,
                  **fields) -> dict:
    """A result whose per-round p50s are ``rounds50`` (p90s ``rounds90``, default 1.1 x), its
    statistics those rounds give; ``fields`` set as given."""
    rounds90 = rounds90 or [x * 1.1 for x in rounds50]
    p50 = sorted(rounds50)[len(rounds50) // 2]
    r = bench_record(arch=arch, runtime=runtime, precision=precision, threads=threads, p50_ms=p50,
                     p90_ms=max(rounds90), p99_ms=max(rounds90), mean_ms=p50, std_ms=0.0, min_ms=min(rounds50),
                     cv=0.01, n_runs=20 * len(rounds50), throughput_ips=1e3 / p50, peak_rss_mb=60.0,
                     cold_start_ms=10.0, file_bytes=1000, params=1, gflops=0.01, gflops_per_s=1.0,
                     peak_fraction=0.1, artifact="x", round_p50_ms=list(rounds50), round_p90_ms=list(rounds90))
    r.update(fields)
    return r


def check_doc(fp32=(4.0, 4.0, 4.0), int8=(1.6, 1.6, 1.6), gemm_ms: float = 25.0, delta: float | None = -0.005) -> dict:
    """A 2-thread results document of DRIFT ONNX Runtime fp32 and int8-static with the rounds
    given, the int8 one measured by check at ``delta`` (None: not measured)."""
    host = host_record(cpu_model="test", isa={}, versions={}, loadavg_before=[0, 0, 0], loadavg_after=[0, 0, 0],
                       gemm_gflops={"2": 80.0}, gemm_unit_ms={"2": gemm_ms})
    for k in ("hostname", "cores_usable"):
        del host[k]
    return bench_doc([rounds_record("onnxruntime", "fp32", fp32),
                      rounds_record("onnxruntime", "int8-static", int8, accuracy_delta=delta,
                                    retention_measured=None if delta is None else measured_retention(delta))],
                     host=host, settings={"preset": "tiny"})


# ------------------------------------------------------------------------------ ONNX files
def export_onnx(model, path, input_shape):
    """``model`` as a dynamo-exported fp32 ONNX file (input ``bands``, output ``logits``, batch
    dimension dynamic) at ``path``."""
    import warnings

    import torch
    x = torch.rand(2, *input_shape[1:])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(model, (x,), str(path), dynamo=True, input_names=["bands"], output_names=["logits"],
                          dynamic_shapes={"x": {0: torch.export.Dim("N")}}, verbose=False)
    return path


def quantize_onnx_static(fp32_path, out_path, calib_x):
    """An int8-static (QDQ) ONNX file of ``fp32_path`` calibrated on ``calib_x`` [N, B, H, W], with
    ONNX Runtime's own quantiser and its defaults: a real int8 graph, whatever it computes."""
    import numpy as np
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, quantize_static

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.samples = iter([{"bands": np.ascontiguousarray(calib_x[i:i + 1], dtype=np.float32)}
                                 for i in range(len(calib_x))])

        def get_next(self):
            return next(self.samples, None)
    quantize_static(str(fp32_path), str(out_path), Reader(), quant_format=QuantFormat.QDQ)
    return out_path


def make_data(model, n_calib: int = 48, n_eval: int = 48, seed: int = 0):
    """Reflectance-like random scenes (per-sample brightness varies) for a random-init ``model``:
    ``(calibration x, evaluation x, labels)``, the labels the fp32 model's own argmax, balanced
    50/50 between the two classes by shifting the last head bias (so any int8 error is a drop)."""
    import numpy as np
    import torch
    rng = np.random.default_rng(seed)
    shape = model.config.input_shape[1:]
    n = n_calib + n_eval
    x = (rng.uniform(0.02, 0.6, (n, *shape)) * rng.uniform(0.2, 1.6, (n, 1, 1, 1))).astype(np.float32)
    with torch.no_grad():
        logits = model(torch.from_numpy(x))
        model.head[-1].bias[1] -= float(torch.median(logits[:, 1] - logits[:, 0]))
        y = model(torch.from_numpy(x[n_calib:])).argmax(1).numpy()
    return x[:n_calib], x[n_calib:], y


def by_name(records) -> dict:
    """Manifest records by their file path."""
    return {r["path"]: r for r in records}


def assert_op_counts(census: dict, **expected: int) -> None:
    """Every expected op count at once (absent op = 0), like onnxruntime's ``check_op_type_count``."""
    wrong = {k: (census.get(k, 0), v) for k, v in expected.items() if census.get(k, 0) != v}
    assert not wrong, "op counts (got, expected): " + ", ".join(f"{k}={g} vs {e}" for k, (g, e) in wrong.items())
