"""Parent side of the bench: find variants, plan interleaved rounds, run one subprocess per
(artifact, thread count) per round, aggregate, and build the results document."""
from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
import sys
from pathlib import Path

from ..errors import BadInput
from ..backends import check_threads
from . import SCHEMA_VERSION
from ..deployed import Deployed
from .discover import carried, discover_variants
from .gemm import PRECISIONS as GEMM_PRECISIONS
from .gemm import peak_precision
from .rounds import MAX_ROUNDS, Round, RoundSpec
from ..catalog import host_latency_note
from ..catalog import runtimes as known_runtimes
from .schema import PRECISIONS, BenchRecord
from .stats import NOISY_CV, StopRule, get_mode
from .worker import MARK, THREAD_ENV

GEMM_N = 1024
#: GEMM peaks measured in this process, by (threads, pin, sizes): one calibration per run, so the
#: two benches of ``drift-edge run`` and a check's re-measurement reuse the first one's peaks
_GEMM_CACHE: dict[tuple, dict] = {}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- argument parsing helpers
def parse_threads(text) -> list[int]:
    """``"1,2,4"`` -> [1, 2, 4]; 0, negatives, non-integers or an empty list raise BadInput."""
    if isinstance(text, (list, tuple)):
        items = [str(t) for t in text]
    else:
        items = [t.strip() for t in str(text if text is not None else "").split(",")]
    if not items or any(t == "" for t in items):
        raise BadInput(f"--threads {text!r}: give positive integers separated by commas, e.g. 1,2,4")
    out = []
    for t in items:
        try:
            v = int(t)
        except ValueError:
            raise BadInput(f"--threads: {t!r} is not an integer; give e.g. 1,2,4") from None
        if v < 1:
            raise BadInput(f"--threads: {v} is not a positive thread count; give e.g. 1,2,4")
        check_threads(v, "--threads")
        if v not in out:
            out.append(v)
    return out


def default_threads() -> list[int]:
    return [2] if os.environ.get("CI") else [1, 2]


def parse_choice(text, valid, flag: str) -> list[str]:
    if text is None:
        return list(valid)
    items = text if isinstance(text, (list, tuple)) else [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise BadInput(f"{flag}: empty; valid: {', '.join(valid)}")
    if "all" in items:
        return list(valid)
    for t in items:
        if t not in valid:
            raise BadInput(f"{flag}: unknown {t!r}; valid: {', '.join(valid)}")
    return list(dict.fromkeys(items))


# ---------------------------------------------------------------- planning and running
def plan_rounds(jobs: list, rounds: int) -> list[list]:
    """Round r runs every job once; the order is rotated by r * len / rounds so that no
    variant always runs first (or last) while the machine drifts."""
    n = len(jobs)
    out = []
    for r in range(rounds):
        off = (r * n) // rounds if n else 0
        out.append(jobs[off:] + jobs[:off])
    return out


#: the package's parent folder: site-packages when installed, the source tree otherwise
PKG_ROOT = str(Path(__file__).resolve().parents[2])
#: how a child starts: ``python -c`` puts the working directory first on sys.path, so it is removed
#: before anything is imported (only the built-in ``sys`` is), the package's own root goes first
#: instead, then the module runs as ``__main__``. ``python -m`` would import a ``numpy.py`` or
#: ``onnxruntime.py`` from the folder the user's shell is in.
_SAFE_MAIN = ("import sys; del sys.path[0]; root = {root!r}; "
              "root in sys.path or sys.path.insert(0, root); "
              "import runpy; runpy.run_module({module!r}, run_name='__main__', alter_sys=True)")


def child_command(module: str, *args: str) -> list[str]:
    """The command line of a drift-edge child process (bench worker, GEMM calibration) that
    imports nothing from the working directory."""
    return [sys.executable, "-c", _SAFE_MAIN.format(root=PKG_ROOT, module=module), *args]


def _child_env(threads: int) -> dict:
    env = dict(os.environ)
    for k in THREAD_ENV:
        env[k] = str(threads)
    return env


def run_child(module: str, spec: dict, threads: int, timeout: float) -> dict:
    cmd = child_command(module, "--spec", json.dumps(spec))
    try:
        cp = subprocess.run(cmd, env=_child_env(threads), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": f"timed out after {timeout:.0f} s"}
    for line in reversed(cp.stdout.splitlines()):
        if line.startswith(MARK):
            return json.loads(line[len(MARK):])
    tail = (cp.stderr or cp.stdout or "").strip().splitlines()
    return {"ok": False, "error": f"worker exited {cp.returncode}: {tail[-1] if tail else 'no output'}"[:500]}


def gemm_peaks(threads: int, *, pin: bool = False, repeats: int = 5, timeout: float = 300) -> dict:
    """The host's GEMM peaks per precision at ``threads`` threads (:mod:`.gemm`, in a child
    process), measured once per process and (threads, pin) like the bench's own."""
    sizes = sorted({GEMM_N, 2 * GEMM_N})
    key = (threads, pin, tuple(sizes))
    if key not in _GEMM_CACHE:
        spec = {"threads": threads, "pin": pin, "sizes": sizes, "precisions": list(GEMM_PRECISIONS),
                "repeats": repeats}
        res = run_child("drift_edge.bench.gemm", spec, threads, timeout)
        if not res.get("ok"):
            return res
        _GEMM_CACHE[key] = res
    return _GEMM_CACHE[key]


#: how the parent knows, before it starts a worker, that a runtime cannot run on this host: the
#: backend's availability probe, ``(ok, why)``, never raising, cached per process. The other
#: runtimes come with drift-edge's own dependencies; a worker still reports any that will not load.
AVAILABILITY = {"executorch": ("drift_edge.backends.executorch.availability", "runtime_available"),
                "openvino": ("drift_edge.backends.openvino.availability", "openvino_available")}


def unavailable(runtimes) -> dict[str, str]:
    """Why each of ``runtimes`` that cannot run here cannot (:data:`AVAILABILITY`), by runtime."""
    import importlib
    out = {}
    for rt in dict.fromkeys(runtimes):
        if rt in AVAILABILITY:
            module, fn = AVAILABILITY[rt]
            ok, why = getattr(importlib.import_module(module), fn)()
            if not ok:
                out[rt] = why
    return out


def runnable(jobs: list, skipped: list, *, named: set, log, verb: str = "bench") -> tuple[list, list]:
    """``jobs`` whose runtime can run here, before any worker starts. A runtime that cannot is
    refused (BadInput) where ``--runtime`` named it (``named``) or nothing else is left to time;
    else its variants join ``skipped`` (status ``skipped``, the probe's reason) and the others are
    timed."""
    missing = unavailable(v.runtime for v, _ in jobs)
    if not missing:
        return jobs, skipped
    if named & set(missing) or all(v.runtime in missing for v, _ in jobs):
        raise BadInput(f"cannot {verb} " + "; ".join(f"{rt} on this host: {why}" for rt, why in missing.items())
                       + f"; or leave {', '.join(missing)} out of --runtime (nothing was measured)")
    for rt, why in missing.items():
        log(f"warning: {rt} variants are not {'timed' if verb == 'bench' else verb + 'd'}: {why}")
    gone = {v.key: v for v, _ in jobs if v.runtime in missing}
    for v in gone.values():
        skipped = skipped + [{"arch": v.arch, "runtime": v.runtime, "precision": v.precision,
                              "path": None if v.path is None else str(v.path), "status": "skipped",
                              "reason": missing[v.runtime], "error": None}]
    return [(v, t) for v, t in jobs if v.key not in gone], skipped


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def run_bench(*, exports="exports", preset: str = "tiny", archs="all", runtimes=None, precisions=None,
              threads=None, batch: int = 1, mode: str = "default", rule: StopRule | None = None,
              rounds: int | None = None, pin: bool = False, spin: bool = True, random_init: bool = False,
              progress: bool = True, select=None, gemm: bool = True, gemm_n: int = GEMM_N,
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
    sizes = sorted({gemm_n, 2 * gemm_n})
    to_calibrate = [t for t in gemm_threads if (t, pin, tuple(sizes)) not in _GEMM_CACHE]
    bar = tqdm(total=len(to_calibrate) + sum(len(r) for r in plan), desc=f"bench {preset}", unit="run",
               file=sys.stderr, disable=not progress, leave=False)
    try:
        for t in gemm_threads:     # once per thread count and process, at most gemm.BUDGET_S each
            key = (t, pin, tuple(sizes))
            if key not in _GEMM_CACHE:
                bar.set_postfix_str(f"GEMM peaks @{t}")
                spec = {"threads": t, "pin": pin, "sizes": sizes, "precisions": list(GEMM_PRECISIONS),
                        "repeats": max(5, rule.min_runs // 2)}
                res = run_child("drift_edge.bench.gemm", spec, t, timeout)
                if res.get("ok"):
                    _GEMM_CACHE[key] = res
                gemm_res[t] = [res]
                bar.update(1)
            else:
                gemm_res[t] = [_GEMM_CACHE[key]]
        for r, order in enumerate(plan):
            for v, t in order:
                bar.set_postfix_str(f"round {r + 1}/{rounds} {v.name} @{t}")
                spec = RoundSpec(runtime=v.runtime, precision=v.precision, arch=v.arch, preset=v.preset,
                                 manifest=None if v.manifest_path is None else str(v.manifest_path),
                                 random_init=v.manifest_path is None, threads=t, batch=batch,
                                 input_shape=(batch, *v.input_shape), rule=rule.to_dict(), pin=pin, spin=spin,
                                 allow_code=allow_code)
                results.setdefault((v.key, t), []).append(
                    Round.parse(run_child("drift_edge.bench.worker", spec.to_dict(), t, timeout)))
                bar.update(1)
    finally:
        bar.close()
    host["loadavg_after"] = _loadavg()
    gemm_best = _best_peaks(gemm_res, log)
    host["gemm_n"] = gemm_n
    host["gemm_flop_convention"] = ("2*n^3 operations per n x n x n GEMM; model FLOPs = 2 * fvcore GFLOPs (MACs); "
                                    "each precision's peak is the best of several kernels and sizes (bench/gemm.py)")
    host["gemm_gflops"] = {str(t): round(g["fp32"]["gflops_per_s"], 3) for t, g in gemm_best.items()}
    host["gemm_unit_ms"] = {str(t): round(2 * 1024 ** 3 / g["fp32"]["gflops_per_s"] / 1e6, 4)
                            for t, g in gemm_best.items()}
    host["gemm_threads_in_force"] = {str(t): r.get("threads_in_force") for t, rs in gemm_res.items()
                                     for r in rs[-1:] if r.get("ok")}
    host["gemm_calibration_s"] = {str(t): r.get("seconds") for t, rs in gemm_res.items() for r in rs[-1:]
                                  if r.get("ok")}
    host["gemm_dropped"] = {str(t): r.get("errors") for t, rs in gemm_res.items() for r in rs[-1:]
                            if r.get("ok") and r.get("errors")}

    records = []
    for v, t in jobs:
        records.append(_aggregate(v, t, batch, results[(v.key, t)], gemm_best.get(t), usable, pin, spin, noisy_cv))
        records[-1].host_class = host["host_class"]
        records[-1].latency_note = host_latency_note(v.runtime, host)   # emulated / off-target
    hold_peaks(records, gemm_best, log, witnesses={v.key for v in variants if peak_witness(v)})
    host["gemm_peaks"] = {str(t): {p: {k: (round(v, 3) if isinstance(v, float) else v) for k, v in pk.items()}
                                   for p, pk in g.items()} for t, g in gemm_best.items()}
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


def _best_peaks(gemm_res: dict[int, list[dict]], log) -> dict[int, dict[str, dict]]:
    """Per thread count and precision, the best peak over every round, and never below the peak
    measured at fewer threads (t threads can always do what fewer did: a calibration slowed by a
    busy neighbour core must not put records above 100 % of their peak); such a peak says
    ``from_threads``."""
    out: dict[int, dict[str, dict]] = {}
    for t, rs in gemm_res.items():
        ok = [g for g in rs if g.get("ok")]
        if not ok:
            log(f"warning: GEMM calibration at {t} thread(s) failed: {rs[-1].get('error')}")
            continue
        best: dict[str, dict] = {}
        for g in ok:
            for prec, pk in g["peaks"].items():
                if prec not in best or pk["gflops_per_s"] > best[prec]["gflops_per_s"]:
                    best[prec] = pk
        out[t] = best
    for t in sorted(out):
        for prec, pk in out[t].items():
            lower = [(out[u][prec]["gflops_per_s"], u) for u in sorted(out) if u < t and prec in out[u]]
            if lower and max(lower)[0] > pk["gflops_per_s"]:
                g, u = max(lower)
                out[t][prec] = {**out[u][prec], "from_threads": u, "measured_gflops_per_s": pk["gflops_per_s"]}
    return out


def peak_witness(v: Deployed) -> bool:
    """Whether what ``v`` achieves may raise the host's peak (:func:`hold_peaks`): drift-edge's own
    eager model, a graph (ONNX, OpenVINO IR: it runs what it holds, verified against its manifest),
    or code this installation signed for its export (drift_edge.trust). Never a TorchScript or .pt2
    that loads only with --trust-code: it may do less work than its manifest's GFLOPs say, and a
    peak raised to its rate would rescale every peak fraction of the run."""
    from ..catalog import runs_code
    from ..trust import made_here
    if not runs_code(v.runtime):
        return True
    return v.record is not None and made_here(v.record, v.manifest)


def hold_peaks(records: list[BenchRecord], peaks: dict[int, dict[str, dict]], log=_log, *,
               witnesses: set | None = None) -> None:
    """A peak is at least what the host was seen to do: where a record's achieved FLOP/s exceeds
    the calibrated peak of its precision at its thread count, the calibration missed the host's
    best kernel, so that peak is raised to the record's rate (``kernel`` names the record,
    ``measured_gflops_per_s`` keeps the calibration's) and the fractions of that precision and
    thread count are recomputed. Only a record whose ``(arch, runtime, precision)`` is in
    ``witnesses`` (:func:`peak_witness`; None: none) raises a peak; another one above its peak is
    only capped. No ``peak_fraction`` is ever above 1."""
    for r in records:
        peak = (peaks.get(r.threads) or {}).get(r.peak_precision or "")
        if peak and r.gflops_per_s and r.gflops_per_s > peak["gflops_per_s"]:
            if (r.arch, r.runtime, r.precision) not in (witnesses or ()):
                log(f"note: {r.arch} {r.runtime}:{r.precision} @{r.threads} reached {r.gflops_per_s:.0f} GFLOP/s, "
                    f"above the calibrated {r.peak_precision} peak {peak['gflops_per_s']:.0f}; it is code this "
                    "installation did not sign (--trust-code), so the peak stays and its fraction is capped at 1")
                continue
            log(f"note: {r.arch} {r.runtime}:{r.precision} @{r.threads} reached {r.gflops_per_s:.0f} GFLOP/s, above "
                f"the calibrated {r.peak_precision} peak {peak['gflops_per_s']:.0f}; that peak is raised to it")
            peaks[r.threads][r.peak_precision] = {
                "gflops_per_s": r.gflops_per_s, "kernel": f"model {r.arch} {r.runtime}:{r.precision} (above calibration)",
                "n": None, "best_ms": r.p50_ms,
                "measured_gflops_per_s": peak.get("measured_gflops_per_s", peak["gflops_per_s"])}
    for r in records:
        peak = (peaks.get(r.threads) or {}).get(r.peak_precision or "")
        if peak and r.gflops_per_s:
            r.peak_fraction = round(min(1.0, r.gflops_per_s / peak["gflops_per_s"]), 5)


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
