"""The bench results document (``--json PATH``, contract in docs/interfaces.md) as dataclasses.

``{"schema_version": 1, "host": {...}, "settings": {...}, "results": [BenchRecord...]}``; ``check``
adds ``"verdicts"``. Latencies are milliseconds per call of one batch; ``gflops`` is fvcore's
count (MACs, batch 1); ``gflops_per_s`` is real FLOP/s: ``2 * gflops * batch / p50_s``;
``peak_fraction = gflops_per_s / host.gemm_gflops[threads]`` (a 2 n^3-FLOP fp32 GEMM, same
thread count, same run).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from . import SCHEMA_VERSION

RUNTIMES = ("torch", "torchscript", "onnxruntime")
PRECISIONS = ("fp32", "int8-dynamic", "int8-static")


@dataclass
class BenchRecord:
    # identity
    arch: str
    preset: str
    runtime: str
    precision: str
    threads: int
    batch: int
    # steady state, milliseconds per call (pooled samples of every round)
    p50_ms: float | None = None
    p90_ms: float | None = None
    p99_ms: float | None = None
    mean_ms: float | None = None
    std_ms: float | None = None
    min_ms: float | None = None
    cv: float | None = None
    n_runs: int = 0
    throughput_ips: float | None = None
    # process
    peak_rss_mb: float | None = None
    cold_start_ms: float | None = None
    load_ms: float | None = None
    # model and artifact
    file_bytes: int | None = None
    params: int | None = None
    gflops: float | None = None
    gflops_per_s: float | None = None
    peak_fraction: float | None = None
    speedup_vs_torch: float | None = None
    noisy: bool = False
    oversubscribed: bool = False
    weights: str = "trained"
    artifact: str | None = None
    sha256: str | None = None
    status: str = "ok"
    # extras
    variant: str = ""
    threads_in_force: int | None = None
    interop_threads: int | None = None
    rounds: int = 0
    round_p50_ms: list = field(default_factory=list)
    round_p90_ms: list = field(default_factory=list)
    stopped_by: list = field(default_factory=list)
    pinned: bool = False
    spin: bool | None = None
    accuracy: float | None = None
    accuracy_delta: float | None = None
    top1_agreement: float | None = None
    int8_mac_share: float | None = None
    injected_delay_ms: float | None = None
    error: str | None = None

    def __post_init__(self):
        if not self.variant:
            self.variant = f"{self.runtime}:{self.precision}"

    @property
    def key(self) -> tuple:
        return (self.arch, self.runtime, self.precision, self.threads)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BenchRecord":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


REQUIRED_RESULT = ("arch", "preset", "runtime", "precision", "threads", "batch", "p50_ms", "p90_ms", "p99_ms",
                   "mean_ms", "std_ms", "min_ms", "cv", "n_runs", "throughput_ips", "peak_rss_mb",
                   "cold_start_ms", "file_bytes", "params", "gflops", "gflops_per_s", "peak_fraction", "noisy",
                   "oversubscribed", "weights", "artifact", "status")
REQUIRED_HOST = ("cpu_model", "cores_logical", "cores_physical", "isa", "versions", "loadavg_before",
                 "loadavg_after", "gemm_gflops")


def validate_results(doc, where: str = "results") -> list[str]:
    """Problems with a results document (empty list when it follows the schema)."""
    errs = []
    if not isinstance(doc, dict):
        return [f"{where}: not a JSON object"]
    if doc.get("schema_version") != SCHEMA_VERSION:
        errs.append(f"{where}: schema_version must be {SCHEMA_VERSION}, got {doc.get('schema_version')!r}")
    host = doc.get("host")
    if not isinstance(host, dict):
        errs.append(f"{where}: host missing")
    else:
        errs += [f"{where}: host.{k} missing" for k in REQUIRED_HOST if k not in host]
    if not isinstance(doc.get("settings"), dict):
        errs.append(f"{where}: settings missing")
    res = doc.get("results")
    if not isinstance(res, list):
        return errs + [f"{where}: results must be a list"]
    for i, r in enumerate(res):
        if not isinstance(r, dict):
            errs.append(f"{where}: results[{i}] is not an object")
            continue
        errs += [f"{where}: results[{i}].{k} missing" for k in REQUIRED_RESULT if k not in r]
        if r.get("runtime") not in RUNTIMES:
            errs.append(f"{where}: results[{i}].runtime {r.get('runtime')!r} not one of {', '.join(RUNTIMES)}")
        if r.get("precision") not in PRECISIONS:
            errs.append(f"{where}: results[{i}].precision {r.get('precision')!r} not one of {', '.join(PRECISIONS)}")
        if not isinstance(r.get("threads"), int) or r.get("threads", 0) < 1:
            errs.append(f"{where}: results[{i}].threads must be a positive integer")
    return errs
