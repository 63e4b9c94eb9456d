"""Parent side of the bench: run one subprocess per (artifact, thread count) per round, in the
order :mod:`.plan` decided, with the host's GEMM peaks of :mod:`.peaks`, and build the results
document from the rounds (:meth:`.schema.BenchRecord.from_rounds`); write and print it."""
from __future__ import annotations

import datetime as _dt
import os
import sys
from pathlib import Path

from ..catalog import host_latency_note
from ..catalog import runtimes as known_runtimes
from ..deployed import Deployed
from ..errors import BadInput
from . import SCHEMA_VERSION, child, peaks
from .discover import carried, discover_variants
from .gemm import peak_precision
from .plan import default_threads, parse_choice, parse_threads, plan_rounds, runnable
from .rounds import MAX_ROUNDS, Round, RoundSpec
from .schema import PRECISIONS, BenchRecord
from .stats import NOISY_CV, StopRule, get_mode


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def run_bench(*, exports="exports", preset: str = "tiny", archs="all", runtimes=None, precisions=None,
              threads=None, batch: int = 1, mode: str = "default", rule: StopRule | None = None,
              rounds: int | None = None, pin: bool = False, spin: bool = True, random_init: bool = False,
              progress: bool = True, select=None, gemm: bool = True, gemm_n: int = peaks.GEMM_N,
              noisy_cv: float = NOISY_CV, variants: list[Deployed] | None = None, log=_log,
              allow_code: bool = False) -> dict:
    """Benchmark and return the results document (schema in docs/interfaces.md).

    ``select``: optional set of ``(arch, runtime, precision, threads)`` to measure only those
    (re-measurement). ``variants``: pre-discovered variants (skips discovery)."""
    from ..hostinfo import core_counts, host_info
    from ..models import get_preset, resolve_archs

    get_preset(preset)
    arch_list = resolve_archs(archs)
    rt_list = parse_choice(runtimes, known_runtimes(), "--runtime")
    pr_list = parse_choice(precisions, PRECISIONS, "--precision")
    thr = parse_threads(threads) if threads is not None else default_threads()
    if not isinstance(batch, int) or batch < 1:
        raise BadInput(f"--batch must be a positive integer, got {batch!r}")
    base_rule, base_rounds = get_mode(mode)
    rule = rule or base_rule
    rounds = int(rounds or base_rounds)
    if not 1 <= rounds <= MAX_ROUNDS:
        raise BadInput(f"rounds must be in 1..{MAX_ROUNDS}, got {rounds}")
    skipped = []
    if variants is None:
        variants, skipped = discover_variants(exports, preset, arch_list, rt_list, pr_list, random_init=random_init,
                                              allow_code=allow_code)
    usable = core_counts()["cores_usable"]
    over = [t for t in thr if t > usable]
    if over:
        log(f"warning: {', '.join(map(str, over))} thread(s) > {usable} usable cores; those records are "
            "marked oversubscribed")
    jobs = [(v, t) for t in thr for v in variants
            if select is None or (v.arch, v.runtime, v.precision, t) in select]
    named = set() if runtimes is None or rt_list == list(known_runtimes()) else set(rt_list)   # --runtime names
    jobs, skipped = runnable(jobs, skipped, named=named, log=log)
    if not jobs:
        raise BadInput("nothing to benchmark for the given selection")
    gemm_threads = sorted({t for _, t in jobs}) if gemm else []
    plan = plan_rounds(jobs, rounds)
    if any(v.weights == "random-init" for v, _ in jobs):
        log("!" * 72 + "\n!! RANDOM-INIT WEIGHTS: some variants are untrained; their latencies are real,\n"
            "!! but no accuracy claim can be made. Records carry weights='random-init'.\n" + "!" * 72)

    host = host_info()
    host.pop("loadavg", None)
    host["loadavg_before"] = _loadavg()
    timeout = rule.max_warmup_s + rule.max_s + 180
    results: dict[tuple, list[dict]] = {}
    gemm_res: dict[int, list[dict]] = {}
    started = _dt.datetime.now(_dt.timezone.utc)
    from tqdm import tqdm
    to_calibrate = peaks.uncalibrated(gemm_threads, pin=pin, gemm_n=gemm_n)
    bar = tqdm(total=len(to_calibrate) + sum(len(r) for r in plan), desc=f"bench {preset}", unit="run",
               file=sys.stderr, disable=not progress, leave=False)
    try:
        for t in gemm_threads:     # once per thread count and process, at most gemm.BUDGET_S each
            if t in to_calibrate:
                bar.set_postfix_str(f"GEMM peaks @{t}")
            gemm_res[t] = [peaks.calibrate(t, pin=pin, gemm_n=gemm_n, repeats=max(5, rule.min_runs // 2),
                                           timeout=timeout)]
            if t in to_calibrate:
                bar.update(1)
        for r, order in enumerate(plan):
            for v, t in order:
                bar.set_postfix_str(f"round {r + 1}/{rounds} {v.name} @{t}")
                spec = RoundSpec(runtime=v.runtime, precision=v.precision, arch=v.arch, preset=v.preset,
                                 manifest=None if v.manifest_path is None else str(v.manifest_path),
                                 random_init=v.manifest_path is None, threads=t, batch=batch,
                                 input_shape=(batch, *v.input_shape), rule=rule.to_dict(), pin=pin, spin=spin,
                                 allow_code=allow_code)
                results.setdefault((v.key, t), []).append(
                    Round.parse(child.run_child("drift_edge.bench.worker", spec.to_dict(), t, timeout)))
                bar.update(1)
    finally:
        bar.close()
    host["loadavg_after"] = _loadavg()
    gemm_best = peaks.best_peaks(gemm_res, log)
    host.update(peaks.host_fields(gemm_res, gemm_best, gemm_n))

    records = []
    for v, t in jobs:
        records.append(_aggregate(v, t, batch, results[(v.key, t)], gemm_best.get(t), usable, pin, spin, noisy_cv))
        records[-1].host_class = host["host_class"]
        records[-1].latency_note = host_latency_note(v.runtime, host)   # emulated / off-target
    peaks.hold_peaks(records, gemm_best, log, witnesses={v.key for v in variants if peaks.peak_witness(v)})
    host["gemm_peaks"] = peaks.rounded(gemm_best)
    _speedups(records)
    settings = {
        "mode": mode, "rule": rule.to_dict(), "rounds": rounds, "threads": thr, "batch": batch,
        "archs": arch_list, "runtimes": rt_list, "precisions": pr_list, "pin": pin, "spin": spin,
        "exports": str(exports), "preset": preset, "noisy_cv": noisy_cv, "random_init": random_init,
        "ci": bool(os.environ.get("CI")), "inject": os.environ.get("DRIFT_EDGE_INJECT_DELAY_MS") or None,
        "started": started.isoformat(timespec="seconds"),
        "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "order": "interleaved rounds, order rotated by r*len/rounds; one subprocess per (artifact, threads, round)",
    }
    doc = {"schema_version": SCHEMA_VERSION, "tool": "drift-edge", "host": host, "settings": settings,
           "provenance": provenance(variants), "results": [r.to_dict() for r in records]}
    if skipped:
        doc["skipped"] = skipped
    return doc


def provenance(variants) -> dict:
    """Where a results file comes from: the command, the tool's version, the host, and the sha256
    of every manifest its variants were discovered in (the artifacts' own are on each record)."""
    import shlex

    from .. import __version__
    from ..fileio import sha256_file
    from ..hostinfo import host_class
    manifests = {}
    for v in variants:
        if v.manifest_path and f"{v.preset}/{v.arch}" not in manifests:
            try:
                manifests[f"{v.preset}/{v.arch}"] = sha256_file(v.manifest_path)
            except OSError:
                manifests[f"{v.preset}/{v.arch}"] = None
    import platform
    return {"command": shlex.join(sys.argv), "tool": f"drift-edge {__version__}", "hostname": platform.node(),
            "host_class": host_class(), "manifests": manifests,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def _aggregate(v: Deployed, t: int, batch: int, runs: list[Round], gemm: dict | None, usable: int,
               pin: bool, spin: bool, noisy_cv: float) -> BenchRecord:
    runs = [r.refused(f"the artifact changed during the bench: this round loaded sha256 {str(r.sha256)[:12]}..., "
                      f"the bench started on {v.sha256[:12]}... (an export replaced the folder?); its timing is "
                      "not kept")
            if r.ok and v.sha256 and r.sha256 != v.sha256 else r
            for r in runs]   # a round that timed another file than the one discovered is not this variant's
    rec = BenchRecord.from_rounds(
        runs, noisy_cv=noisy_cv, arch=v.arch, preset=v.preset, runtime=v.runtime, precision=v.precision, threads=t,
        batch=batch, file_bytes=v.bytes, params=v.params, gflops=v.gflops, weights=v.weights,
        artifact=None if v.path is None else str(v.path), sha256=v.sha256, status=v.status,
        oversubscribed=t > usable, pinned=pin, spin=spin if v.runtime == "onnxruntime" else None, **carried(v))
    peak = (gemm or {}).get(peak_precision(rec.precision))
    if rec.gflops_per_s is not None and peak:
        rec.peak_precision = peak_precision(rec.precision)
        rec.peak_fraction = round(rec.gflops_per_s / peak["gflops_per_s"], 5)
    return rec


def _speedups(records: list[BenchRecord]) -> None:
    base = {(r.arch, r.threads): r.p50_ms for r in records
            if r.runtime == "torch" and r.precision == "fp32" and r.p50_ms}
    for r in records:
        b = base.get((r.arch, r.threads))
        r.speedup_vs_torch = round(b / r.p50_ms, 4) if b and r.p50_ms else None


# ---------------------------------------------------------------- output
def save_results(doc: dict, json_path=None, reports_dir="reports") -> list[Path]:
    """Write ``--json PATH`` and ``<reports>/bench-<preset>-<timestamp>.json`` + ``latest-bench.json``."""
    from ..fileio import write_results
    from ..trust import sign_results
    doc = sign_results(doc)          # with $DRIFT_EDGE_RESULTS_KEY set: check --require-signed verifies it
    return write_results(doc, "bench", doc.get("settings", {}).get("preset", "x"), json_path, reports_dir)


def format_table(doc: dict) -> str:
    """The console table, then one line per record that dropped rounds (:func:`dropped_lines`)."""
    from ..console import bench_table
    return "\n".join([bench_table(doc), *dropped_lines(doc)])


def dropped_lines(doc: dict, limit: int = 3) -> list[str]:
    """``dropped k of n rounds of <arch> <runtime>:<precision> @<t>: <why>`` for each record whose
    timing leaves rounds out (at most ``limit`` reasons each, then how many more): its numbers come
    from the rounds that were kept only."""
    out = []
    for r in doc.get("results", []):
        k = r.get("rounds_dropped") or 0
        if not k:
            continue
        why = list(r.get("rounds_dropped_why") or [])
        more = f"; +{len(why) - limit} more" if len(why) > limit else ""
        what = f"{r['arch']} {r['runtime']}:{r['precision']} @{r['threads']}"
        out.append(f"dropped {k} of {k + (r.get('rounds') or 0)} rounds of {what}: " + "; ".join(why[:limit]) + more)
    return out
