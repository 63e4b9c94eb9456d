"""The host's GEMM peaks, parent side: one calibration (:mod:`.gemm`, in a child process) per thread
count and process, the best peak per precision over a run, and the rule that a peak is at least
what the host was seen to do (:func:`hold_peaks`, only for records that may witness it)."""
from __future__ import annotations

import sys

from ..deployed import Deployed
from . import child
from .gemm import PRECISIONS as GEMM_PRECISIONS
from .schema import BenchRecord

GEMM_N = 1024
#: GEMM peaks measured in this process, by (threads, pin, sizes): one calibration per run, so the
#: two benches of ``drift-edge run`` and a check's re-measurement reuse the first one's peaks
_GEMM_CACHE: dict[tuple, dict] = {}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def sizes_for(gemm_n: int = GEMM_N) -> list[int]:
    return sorted({gemm_n, 2 * gemm_n})


def uncalibrated(threads, *, pin: bool, gemm_n: int = GEMM_N) -> list[int]:
    """Those of ``threads`` whose peaks this process has not measured yet."""
    return [t for t in threads if (t, pin, tuple(sizes_for(gemm_n))) not in _GEMM_CACHE]


def calibrate(threads: int, *, pin: bool = False, gemm_n: int = GEMM_N, repeats: int = 5,
              timeout: float = 300) -> dict:
    """The host's GEMM peaks per precision at ``threads`` threads (the calibration child's result,
    ``{"ok": false, "error"}`` where it failed), measured once per process and (threads, pin, sizes)."""
    sizes = sizes_for(gemm_n)
    key = (threads, pin, tuple(sizes))
    if key not in _GEMM_CACHE:
        spec = {"threads": threads, "pin": pin, "sizes": sizes, "precisions": list(GEMM_PRECISIONS),
                "repeats": repeats}
        res = child.run_child("drift_edge.bench.gemm", spec, threads, timeout)
        if not res.get("ok"):
            return res
        _GEMM_CACHE[key] = res
    return _GEMM_CACHE[key]


def gemm_peaks(threads: int, *, pin: bool = False, repeats: int = 5, timeout: float = 300) -> dict:
    """The host's GEMM peaks at ``threads`` threads at the default sizes (:func:`calibrate`)."""
    return calibrate(threads, pin=pin, repeats=repeats, timeout=timeout)


def host_fields(gemm_res: dict[int, list[dict]], best: dict[int, dict[str, dict]], gemm_n: int) -> dict:
    """What a results file's ``host`` says of the calibration: the fp32 peak and unit time per
    thread count, its threads in force, seconds and dropped kernels (the peaks themselves are
    written after :func:`hold_peaks`)."""
    last = {t: rs[-1] for t, rs in gemm_res.items() if rs and rs[-1].get("ok")}
    return {
        "gemm_n": gemm_n,
        "gemm_flop_convention": ("2*n^3 operations per n x n x n GEMM; model FLOPs = 2 * fvcore GFLOPs (MACs); "
                                 "each precision's peak is the best of several kernels and sizes (bench/gemm.py)"),
        "gemm_gflops": {str(t): round(g["fp32"]["gflops_per_s"], 3) for t, g in best.items()},
        "gemm_unit_ms": {str(t): round(2 * 1024 ** 3 / g["fp32"]["gflops_per_s"] / 1e6, 4) for t, g in best.items()},
        "gemm_threads_in_force": {str(t): r.get("threads_in_force") for t, r in last.items()},
        "gemm_calibration_s": {str(t): r.get("seconds") for t, r in last.items()},
        "gemm_dropped": {str(t): r.get("errors") for t, r in last.items() if r.get("errors")},
    }


def rounded(best: dict[int, dict[str, dict]]) -> dict:
    """The peaks as a results file's ``host.gemm_peaks`` holds them."""
    return {str(t): {p: {k: (round(v, 3) if isinstance(v, float) else v) for k, v in pk.items()}
                     for p, pk in g.items()} for t, g in best.items()}


def best_peaks(gemm_res: dict[int, list[dict]], log) -> dict[int, dict[str, dict]]:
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
