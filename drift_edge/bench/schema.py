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

from ..artifacts import PRECISIONS as _ARTIFACT_PRECISIONS
from ..catalog import BUILTIN_RUNTIMES, runtimes
from ..catalog import info as backend_info
from ..hostinfo import MAX_THREADS
from ..records import is_finite_number, is_int
from ..retention import VERDICTS
from ..retention import document_problems as retention_problems

#: ``torch`` is eager PyTorch from the checkpoint; the others run an exported artifact. The
#: built-in ones: a backend plugin adds its own, so checks ask :func:`drift_edge.catalog.info`
RUNTIMES = BUILTIN_RUNTIMES
PRECISIONS = _ARTIFACT_PRECISIONS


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
    # the bare runtime call (``session.run``, no input checks, softmax or arg-max), same worker
    bare_p50_ms: float | None = None
    bare_p90_ms: float | None = None
    overhead_ms: float | None = None     # p50 of what Classifier.predict adds around the runtime call, timed alone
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
    execution_precision: str | None = None   # what the runtime reports it executes (e.g. bf16)
    verified: bool | None = None              # the worker loaded a manifest-verified artifact
    peak_precision: str | None = None         # the precision of the GEMM peak in peak_fraction
    host_class: str | None = None             # the CPU class that measured it (drift_edge.hostinfo)
    latency_note: str | None = None           # not the target CPU's latency (drift_edge.catalog.latency_note)
    rounds: int = 0
    # rounds run but not kept (a worker that failed, a round that loaded another file than the one
    # discovered), and why, one "round k: reason" each; absent from files written before: 0 and []
    rounds_dropped: int = 0
    rounds_dropped_why: list = field(default_factory=list)
    round_p50_ms: list = field(default_factory=list)
    round_p90_ms: list = field(default_factory=list)
    stopped_by: list = field(default_factory=list)
    pinned: bool = False
    spin: bool | None = None
    accuracy: float | None = None
    accuracy_delta: float | None = None
    top1_agreement: float | None = None
    int8_mac_share: float | None = None
    float_conv_unexpected: int | None = None   # float Convs left in the optimised int8 graph (export census)
    # the export's retention against fp32 (drift_edge.retention.compare(...).to_dict(); random-init
    # weights: n, top1_agreement, kl_mean, logit_cosine only), so check judges from a results file
    retention: dict | None = None
    # what ``drift-edge check`` measured itself through the deploy session on the held-out samples
    # (drift_edge.heldout): the figure an accuracy budget is judged on; ``retention`` is the claim
    retention_measured: dict | None = None
    injected_delay_ms: float | None = None
    error: str | None = None
    # the pooled samples (ms) of every kept round that the statistics above were derived from
    # (:meth:`from_rounds`); not written to a results file, whose shape stays: a record read back
    # (:meth:`from_dict`) carries the statistics it was written with and no samples
    samples_ms: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self):
        if not self.variant:
            self.variant = f"{self.runtime}:{self.precision}"

    @property
    def key(self) -> tuple:
        return (self.arch, self.runtime, self.precision, self.threads)

    def to_dict(self) -> dict:
        out = asdict(self)
        del out["samples_ms"]
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "BenchRecord":
        """A results file's record; a partial one (``validate_results(complete=False)``: only its
        :data:`IDENTITY_RESULT`, as ``report`` merges older files) reads with no preset or batch (None)."""
        names = {f.name for f in fields(cls)} - {"samples_ms"}
        return cls(**{"preset": None, "batch": None, **{k: v for k, v in d.items() if k in names}})

    @classmethod
    def from_rounds(cls, rounds, *, noisy_cv: float | None = None, **identity) -> "BenchRecord":
        """The record of one (variant, thread count) from its rounds (:class:`~.rounds.Round`), the
        failed ones included: ``identity`` is what the bench knows of the variant (arch ... status,
        file_bytes, gflops...). The kept rounds' samples are pooled (:attr:`samples_ms`) and every
        statistic derives from them: p50 / p90 / p99 / mean / std (n - 1) / min / cv, throughput,
        ``noisy`` (cv above ``noisy_cv``), FLOP/s; per round its p50 and p90 (what ``check`` takes
        the median of); the cold start, load and bare-call figures; the rounds not kept and why.
        No round kept: ``failed-bench`` with the last round's error."""
        from .stats import NOISY_CV, cv, mean, median, percentile, std
        runs = list(rounds)
        ok = [r for r in runs if r.ok]
        rss = [r.peak_rss_mb for r in runs if r.peak_rss_mb is not None]
        base = {**identity, "rounds_dropped": len(runs) - len(ok), "peak_rss_mb": round(max(rss), 2) if rss else None,
                "rounds_dropped_why": [f"round {i + 1}: " + " ".join((r.error or "no result").split())
                                       for i, r in enumerate(runs) if not r.ok]}
        if not ok:
            return cls(**{**base, "status": "failed-bench", "error": runs[-1].error if runs else "not run"})
        if len(ok) < len(runs):
            base["error"] = (f"{len(runs) - len(ok)} of {len(runs)} rounds dropped: "
                             + next(r.error for r in runs if not r.ok))
        pooled = tuple(s for r in ok for s in r.samples_ms)
        m, c = mean(pooled), cv(pooled)
        batch = identity["batch"]
        tif = {r.threads_in_force for r in ok}
        bare = [s for r in ok for s in r.bare_samples_ms]
        wrap = [s for r in ok for s in r.wrapper_samples_ms]
        rec = cls(
            **base, samples_ms=pooled,
            p50_ms=round(percentile(pooled, 50), 6), p90_ms=round(percentile(pooled, 90), 6),
            p99_ms=round(percentile(pooled, 99), 6), mean_ms=round(m, 6), std_ms=round(std(pooled), 6),
            min_ms=round(min(pooled), 6), cv=round(c, 6), n_runs=len(pooled),
            throughput_ips=round(batch / (m / 1e3), 6) if m > 0 else 0.0,
            noisy=bool(c > (NOISY_CV if noisy_cv is None else noisy_cv)),
            round_p50_ms=[round(median(r.samples_ms), 6) for r in ok],
            round_p90_ms=[round(percentile(r.samples_ms, 90), 6) for r in ok],
            rounds=len(ok), stopped_by=[r.stopped_by for r in ok],
            cold_start_ms=round(median([r.cold_start_ms for r in ok]), 3),
            load_ms=round(median([r.load_ms for r in ok]), 3),
            threads_in_force=ok[-1].threads_in_force if len(tif) == 1 else sorted(tif, key=lambda x: (x is None, x))[0],
            interop_threads=ok[-1].interop_threads, execution_precision=ok[-1].execution_precision,
            verified=all(r.verified for r in ok),
            bare_p50_ms=round(median(bare), 6) if bare else None,
            bare_p90_ms=round(percentile(bare, 90), 6) if bare else None,
            # timed on its own (the wrapper's checks and softmax), not the difference of two noisy p50s
            overhead_ms=round(median(wrap), 6) if wrap else None,
            injected_delay_ms=ok[-1].injected_delay_ms)
        if rec.gflops and rec.p50_ms:
            rec.gflops_per_s = round(2 * rec.gflops * batch / (rec.p50_ms / 1e3), 4)
        return rec


REQUIRED_RESULT = ("arch", "preset", "runtime", "precision", "threads", "batch", "p50_ms", "p90_ms", "p99_ms",
                   "mean_ms", "std_ms", "min_ms", "cv", "n_runs", "throughput_ips", "peak_rss_mb",
                   "cold_start_ms", "file_bytes", "params", "gflops", "gflops_per_s", "peak_fraction", "noisy",
                   "oversubscribed", "weights", "artifact", "status")
REQUIRED_HOST = ("cpu_model", "cores_logical", "cores_physical", "isa", "versions", "loadavg_before",
                 "loadavg_after", "gemm_gflops")


# Bounds of the identity fields: beyond them a document is not a real measurement.
MAX_BATCH = 65536
MAX_ERRORS = 20

IDENTITY_RESULT = ("arch", "runtime", "precision", "threads")
_STR = ("arch", "preset", "runtime", "precision", "status", "variant", "weights")
_STR_OR_NULL = ("artifact", "sha256", "error", "host", "execution_precision", "peak_precision", "host_class",
                "latency_note")
_INT = {"n_runs": 0, "rounds": 0, "rounds_dropped": 0}                # field: minimum
_INT_OR_NULL = {"file_bytes": 0, "params": 0, "interop_threads": 0, "threads_in_force": 1,
                "float_conv_unexpected": 0}
_NUM_OR_NULL = ("cv", "throughput_ips", "peak_rss_mb", "gflops", "gflops_per_s", "peak_fraction",
                "speedup_vs_torch", "int8_mac_share", "accuracy", "top1_agreement")
_SIGNED_OR_NULL = ("accuracy_delta", "overhead_ms")                   # finite, may be negative
_FRACTION = ("accuracy", "top1_agreement", "int8_mac_share")           # also <= 1
_BOOL = ("noisy", "oversubscribed", "pinned", "remeasured")
_BOOL_OR_NULL = ("spin", "verified")
_NUM_LISTS = ("round_p50_ms", "round_p90_ms")
_LISTS = ("stopped_by",)
_STR_LISTS = ("rounds_dropped_why",)


#: what a retention's verdict can be (drift_edge.retention.verdict)
RETENTION_VERDICTS = VERDICTS


def _result_problems(r: dict, at: str, complete: bool) -> list[str]:
    errs = []
    need = REQUIRED_RESULT if complete else IDENTITY_RESULT
    errs += [f"{at}.{k} missing" for k in need if k not in r]
    for k in _STR:
        if k in r and (not isinstance(r[k], str) or not r[k]):
            errs.append(f"{at}.{k} must be a non-empty string, got {r[k]!r}")
    for k in _STR_OR_NULL:
        if r.get(k) is not None and not isinstance(r[k], str):
            errs.append(f"{at}.{k} must be a string or null, got {r[k]!r}")
    if isinstance(r.get("runtime"), str) and backend_info(r["runtime"]) is None:
        errs.append(f"{at}.runtime {r['runtime']!r} not one of {', '.join(runtimes())}")
    if isinstance(r.get("precision"), str) and r["precision"] not in PRECISIONS:
        errs.append(f"{at}.precision {r['precision']!r} not one of {', '.join(PRECISIONS)}")
    for k, hi in (("threads", MAX_THREADS), ("batch", MAX_BATCH)):
        if k in r and not (is_int(r[k]) and 1 <= r[k] <= hi):
            errs.append(f"{at}.{k} must be a positive integer up to {hi}, got {r[k]!r}")
    for k, lo in _INT.items():
        if k in r and not (is_int(r[k]) and r[k] >= lo):
            errs.append(f"{at}.{k} must be an integer >= {lo}, got {r[k]!r}")
    for k, lo in _INT_OR_NULL.items():
        if r.get(k) is not None and not (is_int(r[k]) and r[k] >= lo):
            errs.append(f"{at}.{k} must be an integer >= {lo} or null, got {r[k]!r}")
    for k in _BOOL:
        if k in r and not isinstance(r[k], bool):
            errs.append(f"{at}.{k} must be true or false, got {r[k]!r}")
    for k in _BOOL_OR_NULL:
        if r.get(k) is not None and not isinstance(r[k], bool):
            errs.append(f"{at}.{k} must be true, false or null, got {r[k]!r}")
    for k in _NUM_LISTS:
        if k in r and not (isinstance(r[k], list) and all(is_finite_number(x) and x >= 0 for x in r[k])):
            errs.append(f"{at}.{k} must be a list of finite non-negative numbers, got {r[k]!r}")
    for k in _LISTS:
        if k in r and not isinstance(r[k], list):
            errs.append(f"{at}.{k} must be a list, got {r[k]!r}")
    for k in _STR_LISTS:
        if k in r and not (isinstance(r[k], list) and all(isinstance(x, str) for x in r[k])):
            errs.append(f"{at}.{k} must be a list of strings, got {r[k]!r}")
    timing = [k for k in r if k.endswith("_ms") and k not in _NUM_LISTS and k not in _SIGNED_OR_NULL]
    for k in (*timing, *_NUM_OR_NULL):
        v = r.get(k)
        if v is not None and not (is_finite_number(v) and v >= 0):
            errs.append(f"{at}.{k} must be a finite non-negative number or null, got {v!r}")
        elif k in _FRACTION and v is not None and v > 1:
            errs.append(f"{at}.{k} is a fraction (0..1), got {v!r}")
    for k in _SIGNED_OR_NULL:
        if r.get(k) is not None and not is_finite_number(r[k]):
            errs.append(f"{at}.{k} must be a finite number or null, got {r[k]!r}")
    errs += retention_problems(r.get("retention"), f"{at}.retention")
    errs += retention_problems(r.get("retention_measured"), f"{at}.retention_measured")
    return errs


def host_problems(host: dict, at: str, complete: bool) -> list[str]:
    errs = [f"{at}.{k} missing" for k in REQUIRED_HOST if k not in host] if complete else []
    if host.get("cpu_model") is not None and not isinstance(host["cpu_model"], str):
        errs.append(f"{at}.cpu_model must be a string, got {host['cpu_model']!r}")
    for k in ("hostname",):
        if host.get(k) is not None and not isinstance(host[k], str):
            errs.append(f"{at}.{k} must be a string, got {host[k]!r}")
    for k in ("cores_logical", "cores_physical", "cores_usable"):
        if host.get(k) is not None and not (is_int(host[k]) and 1 <= host[k] <= 1 << 20):
            errs.append(f"{at}.{k} must be a positive integer, got {host[k]!r}")
    for k in ("isa", "versions"):
        if k in host and not isinstance(host[k], dict):
            errs.append(f"{at}.{k} must be an object, got {host[k]!r}")
    for k in ("loadavg", "loadavg_before", "loadavg_after"):
        v = host.get(k)
        if v is not None and not (isinstance(v, list) and all(is_finite_number(x) and x >= 0 for x in v)):
            errs.append(f"{at}.{k} must be a list of non-negative numbers or null, got {v!r}")
    for k in ("gemm_gflops", "gemm_unit_ms"):
        v = host.get(k)
        if v is not None and not (isinstance(v, dict) and all(is_finite_number(x) and x > 0 for x in v.values())):
            errs.append(f"{at}.{k} must map thread counts to positive numbers, got {v!r}")
    # run under a user-mode emulator (drift_edge.hostinfo.emulation): no latency of it is one
    if host.get("emulated") is not None and not isinstance(host["emulated"], bool):
        errs.append(f"{at}.emulated must be true, false or null, got {host['emulated']!r}")
    if host.get("emulator") is not None and not isinstance(host["emulator"], str):
        errs.append(f"{at}.emulator must be a string or null, got {host['emulator']!r}")
    ev = host.get("emulation_evidence")
    if ev is not None and not (isinstance(ev, list) and all(isinstance(x, str) for x in ev)):
        errs.append(f"{at}.emulation_evidence must be a list of strings or null, got {ev!r}")
    return errs


def validate_results(doc, where: str = "results", *, complete: bool = True) -> list[str]:
    """Problems with a bench results document (``drift-edge bench --json``; an empty list when
    it follows the schema), each ``"<where>: <field> <what is wrong>"``, at most ``MAX_ERRORS``.

    Types are checked wherever a field is present: ``arch``, ``preset``, ``runtime``,
    ``precision``, ``status``, ``weights`` non-empty strings (runtime and precision from
    :data:`RUNTIMES` / :data:`PRECISIONS`); ``threads`` and ``batch`` integers in
    1..``MAX_THREADS`` / ``MAX_BATCH``; every ``*_ms`` field and every other numeric field
    finite and non-negative or null (``accuracy_delta`` and ``overhead_ms`` may be negative;
    fractions <= 1);
    lists (``round_p50_ms``...), objects (``host.isa``...) and booleans where the schema has them;
    ``retention`` an object or null, its paired counts non-negative integers that add up to ``n``,
    its intervals ``[low, high]`` and its verdict one of :data:`RETENTION_VERDICTS`.
    ``complete=True`` (what ``check`` judges) also requires every field of
    :data:`REQUIRED_RESULT` and :data:`REQUIRED_HOST` and a ``settings`` object;
    ``complete=False`` (what ``report`` merges: older or partial files) requires only a
    ``host`` object and each result's :data:`IDENTITY_RESULT`."""
    errs: list[str] = []
    if not isinstance(doc, dict):
        return [f"{where}: not a JSON object"]
    if doc.get("schema_version") != SCHEMA_VERSION or isinstance(doc.get("schema_version"), bool):
        errs.append(f"{where}: schema_version must be {SCHEMA_VERSION}, got {doc.get('schema_version')!r}")
    host = doc.get("host")
    if not isinstance(host, dict):
        errs.append(f"{where}: host must be an object, got {'nothing' if host is None else repr(host)}")
    else:
        errs += [f"{where}: {e}" for e in host_problems(host, "host", complete)]
    settings = doc.get("settings")
    if (complete and not isinstance(settings, dict)) or (settings is not None and not isinstance(settings, dict)):
        errs.append(f"{where}: settings must be an object")
    for k in ("skipped", "verdicts"):
        if k in doc and not isinstance(doc[k], list):
            errs.append(f"{where}: {k} must be a list")
    res = doc.get("results")
    if not isinstance(res, list):
        return (errs + [f"{where}: results must be a list"])[:MAX_ERRORS]
    for i, r in enumerate(res):
        if len(errs) >= MAX_ERRORS:
            break
        if not isinstance(r, dict):
            errs.append(f"{where}: results[{i}] is not an object")
            continue
        errs += [f"{where}: {e}" for e in _result_problems(r, f"results[{i}]", complete)]
    return errs[:MAX_ERRORS]


def require_valid_results(doc, where: str = "results", *, complete: bool = True) -> dict:
    """``doc`` when :func:`validate_results` finds nothing; else BadInput (exit 2) with the first
    problem, how many more there are, and what to do."""
    errs = validate_results(doc, where, complete=complete)
    if errs:
        from ..errors import BadInput
        more = f" (+{len(errs) - 1} more problem{'s' if len(errs) > 2 else ''})" if len(errs) > 1 else ""
        raise BadInput(f"{errs[0]}{more}; give a file written by `drift-edge bench --json`")
    return doc
