"""What the commands print: the bench results and the budget verdicts as console tables, through
the one renderer (:mod:`drift_edge.mdtable`)."""
from __future__ import annotations

from . import mdtable

__all__ = ["bench_table", "verdict_table"]


def _f(x, fmt="{:.2f}"):
    return None if x is None else fmt.format(x)


def _same_precision(executed: str, labelled: str) -> bool:
    """Whether what the runtime reports it executes is what the record is labelled (f32 = fp32,
    int8 = int8-static/dynamic); a mixed execution is not the label."""
    e = {"f32": "fp32"}.get(executed, executed)
    return e == labelled or (e == "int8" and labelled.startswith("int8"))


def _flags(r: dict) -> str:
    flags = []
    if r.get("noisy"):
        flags.append(f"noisy(cv {r['cv']:.2f})")
    if r.get("oversubscribed"):
        flags.append("oversubscribed")
    if r.get("status") != "ok":
        flags.append(str(r.get("status")))
    if r.get("weights") == "random-init":
        flags.append("RANDOM-INIT")
    if r.get("injected_delay_ms"):
        flags.append(f"INJECTED +{r['injected_delay_ms']:g} ms")
    if r.get("threads_in_force") not in (None, r["threads"]):
        flags.append(f"threads in force {r['threads_in_force']}")
    ex = r.get("execution_precision")
    if ex is not None and _same_precision(ex, r["precision"]) is False:
        flags.append(f"executes {ex}")
    if r.get("latency_note"):            # built for another CPU family (drift_edge.catalog.latency_note)
        flags.append("OFF-TARGET")
    return " ".join(flags)


def _off_target_lines(results) -> list[str]:
    """What an OFF-TARGET flag means, once per runtime and note."""
    notes = sorted({(r["runtime"], r["latency_note"]) for r in results if r.get("latency_note")})
    return [f"OFF-TARGET {rt}: {note}: parity and retention carry over to the target, this latency does not "
            f"(bench it on the target; docs/executorch.md)" for rt, note in notes]


def bench_table(doc: dict) -> str:
    """One row per (variant, threads): predict p50 (the headline), the bare runtime call, p90,
    speed-up over eager, share of the precision's GEMM peak, cold start, peak RSS, flags."""
    rows = []
    for r in doc["results"]:
        pf = r.get("peak_fraction")
        rows.append([r["arch"], r["runtime"], r["precision"], r["threads"], _f(r.get("p50_ms"), "{:.3f}"),
                     _f(r.get("bare_p50_ms"), "{:.3f}"), _f(r.get("p90_ms"), "{:.3f}"),
                     _f(r.get("speedup_vs_torch"), "{:.2f}x"), _f(None if pf is None else 100 * pf, "{:.1f}"),
                     _f(r.get("cold_start_ms"), "{:.0f}"), _f(r.get("peak_rss_mb"), "{:.0f}"), _flags(r)])
    table = mdtable.console(["arch", "runtime", "precision", "thr", "p50 ms", "bare ms", "p90 ms", "vs eager",
                             "peak%", "cold ms", "rss MB", "flags"], rows, align="lllrrrrrrrrl")
    h = doc["host"]
    peaks = "; ".join(f"{t} thr " + ", ".join(f"{p} {pk['gflops_per_s']:.0f}" for p, pk in pp.items())
                      for t, pp in h.get("gemm_peaks", {}).items())
    return "\n".join([
        table,
        f"host: {h.get('cpu_model')} ({h.get('cores_usable', h.get('cores_logical'))} usable cores); "
        f"GEMM peaks GFLOP/s: {peaks or 'n/a'}; loadavg {h.get('loadavg_before')} -> {h.get('loadavg_after')}",
        "p50: Classifier.predict (what deploys: input checks, copy, softmax); bare: the runtime call alone; "
        "vs eager: p50 speed-up over PyTorch eager fp32 at the same threads; peak%: 2*fvcore GFLOPs*batch/p50 "
        "as a share of the GEMM peak of the record's own precision", *_off_target_lines(doc["results"])])


def verdict_table(verdicts, fmt) -> str:
    """One row per verdict; ``fmt(value, unit)`` formats budget and measured values. An accuracy
    drop (measured by check) shows its 95 % interval."""
    rows = []
    for v in verdicts:
        ref = v.reference
        same_rt = ref and ref != "gemm" and ref.split(":")[0] == v.runtime_precision[0]
        what = v.metric + (f"/{ref.split(':')[-1] if same_rt else ref}" if ref else "")
        verdict = v.verdict + (" (re-measured)" if v.remeasured else "") + \
            (f" vs {ref}" if ref and v.verdict == "FAIL" else "")
        measured = fmt(v.measured, v.unit)
        ci = v.drop_ci_pts
        if ci and v.measured is not None:        # an accuracy drop judged on its interval
            measured += f" [{ci[0]:.2f}, {ci[1]:.2f}]"
        rows.append([v.budget[:28], v.arch, v.variant, v.threads or "-", what,
                     fmt(v.budget_value, v.unit), measured,
                     None if v.margin is None else format(v.margin * 100, "+.0f") + "%", verdict])
    return mdtable.console(["budget", "arch", "variant", "thr", "metric", "budget", "measured", "margin", "verdict"],
                           rows, align="lllrlrrrl")
