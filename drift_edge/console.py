"""What the commands print: the bench results and the budget verdicts as console tables, through
the one renderer (:mod:`drift_edge.mdtable`); how a host is named (:func:`host_label`), how
skipped variants are told (:func:`skipped_lines`) and how a time in ms is written (:func:`fmt_ms`),
the same way in the console and the report. A name, reason or note read from a results file is
printed on one line with its control characters made visible (:func:`drift_edge.mdtable.one_line`):
never a terminal escape sequence."""
from __future__ import annotations

import re

from . import mdtable

__all__ = ["bench_table", "cpu_name", "fmt_ms", "host_label", "skipped_lines", "verdict_table"]

#: trademark marks, and the filler words of a ``/proc/cpuinfo`` model name: "CPU" before the clock,
#: "Processor" before the clock or at the end
_CPU_NOISE = re.compile(r"\((?:R|TM)\)|\sCPU(?=\s*@)|\sProcessor(?=\s*(?:@|$))", re.IGNORECASE)


def fmt_ms(x) -> str:
    """A time in ms (a budget, a latency) with the digits that matter: 3 decimals under 1 ms, 2 under
    100, 1 above, and 3 significant digits under 0.01 ms, so a time that is not zero never reads as
    zero (a 0.0001 ms budget is ``0.0001``, never ``0.000``); "—" for what is not a number."""
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        return "—"
    a = abs(x)
    if 0 < a < 0.01:
        return f"{x:.3g}"
    return f"{x:.3f}" if a < 1 else f"{x:.2f}" if a < 100 else f"{x:.1f}"


def cpu_name(model) -> str:
    """A CPU model name without its trademark marks and filler words: ``Intel(R) Xeon(R) Processor
    @ 2.60GHz`` -> ``Intel Xeon @ 2.60GHz``; ``unknown CPU`` where none was recorded."""
    name = re.sub(r"\s+", " ", _CPU_NOISE.sub(" ", str(model or ""))).strip()
    return mdtable.one_line(name) or "unknown CPU"


def host_label(host: dict | None) -> str:
    """How a host is named to a reader, from a results file's ``host`` block: CPU model, host class
    and the cores the run could use, e.g. ``AMD EPYC (avx2, 2 cores)``. Results of older versions
    without ``host_class`` get the class their ISA flags make (:func:`drift_edge.hostinfo.host_class_of`).
    Never the hostname: a cloud VM's is ``vm`` or a random string, and says nothing of the machine."""
    from .hostinfo import host_class_of
    host = host or {}
    cores = next((host[k] for k in ("cores_usable", "cores_logical")
                  if isinstance(host.get(k), int) and not isinstance(host.get(k), bool) and host[k] > 0), None)
    what = [host_class_of(host)] + ([f"{cores} core{'s' if cores != 1 else ''}"] if cores else [])
    if host.get("emulated") is True:     # drift_edge.hostinfo.emulation: an emulated CPU, never the board
        what.append(f"emulated by {host.get('emulator') or 'an emulator'}")
    return mdtable.one_line(f"{cpu_name(host.get('cpu_model'))} ({', '.join(what)})")


def skipped_lines(skipped, label=None) -> list[str]:
    """One line per runtime, precision and reason for variants skipped (not failed) because this host
    cannot build or run them: ``OpenVINO bf16 skipped for 5 variants (tiny: raw-only, drift; edge:
    drift): <the records' reason>``. ``skipped``: ``(preset, arch, runtime, precision, reason)``
    tuples (a repeat counts once); ``label(runtime, precision)`` names the variant (default: the
    catalog's runtime label and the precision)."""
    if label is None:
        from .catalog import label as rt_label

        def label(rt, prec):
            return f"{rt_label(rt)} {prec}"
    groups: dict[tuple, list[tuple]] = {}
    for preset, arch, rt, prec, reason in skipped:
        members = groups.setdefault((rt, prec, str(reason or "no reason recorded").strip()), [])
        if (preset, arch) not in members:
            members.append((preset, arch))
    out = []
    for (rt, prec, reason), members in groups.items():
        by_preset: dict[str, list[str]] = {}
        for preset, arch in members:
            by_preset.setdefault(str(preset), []).append(str(arch))
        which = "; ".join(f"{p}: {', '.join(a)}" for p, a in by_preset.items())
        n = len(members)
        out.append(mdtable.one_line(f"{label(rt, prec)} skipped for {n} variant{'s' if n != 1 else ''} ({which}): "
                                    f"{reason}"))
    return out


def _f(x, fmt="{:.2f}"):
    return None if x is None else fmt.format(x)


def _same_precision(executed: str, labelled: str) -> bool:
    """Whether what the runtime reports it executes is what the record is labelled (f32 = fp32,
    int8 = int8-static/dynamic); a mixed execution is not the label."""
    e = {"f32": "fp32"}.get(executed, executed)
    return e == labelled or (e == "int8" and labelled.startswith("int8"))


def _flags(r: dict) -> str:
    from .catalog import is_emulated_note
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
    if is_emulated_note(r.get("latency_note")):   # measured under an emulator (catalog.emulation_note)
        flags.append("EMULATED")
    elif r.get("latency_note"):          # built for another CPU family (drift_edge.catalog.latency_note)
        flags.append("OFF-TARGET")
    return " ".join(flags)


def _off_target_lines(results) -> list[str]:
    """What an EMULATED flag means, once per note, and an OFF-TARGET one, once per runtime and note."""
    from .catalog import is_emulated_note
    emulated = sorted({r["latency_note"] for r in results if is_emulated_note(r.get("latency_note"))})
    notes = sorted({(r["runtime"], r["latency_note"]) for r in results
                    if r.get("latency_note") and not is_emulated_note(r["latency_note"])})
    return ([f"EMULATED: {note}: every time in this table is the emulator's; outputs, kernels chosen and exit "
             "codes carry over to the board, no latency does (never ranked, never judged: bench on the board)"
             for note in emulated]
            + [f"OFF-TARGET {rt}: {note}: parity and retention carry over to the target, this latency does not "
               f"(bench it on the target; docs/executorch.md)" for rt, note in notes])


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
    notes = [
        f"host: {host_label(h)}; "
        f"GEMM peaks GFLOP/s: {peaks or 'n/a'}; loadavg {h.get('loadavg_before')} -> {h.get('loadavg_after')}",
        "p50: Classifier.predict (what deploys: input checks, copy, softmax); bare: the runtime call alone; "
        "vs eager: p50 speed-up over PyTorch eager fp32 at the same threads; peak%: 2*fvcore GFLOPs*batch/p50 "
        "as a share of the GEMM peak of the record's own precision", *_off_target_lines(doc["results"])]
    return "\n".join([table, *map(mdtable.one_line, notes)])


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
