"""The profile's tables and sentences, built once and printed as console or markdown
(:mod:`drift_edge.mdtable`): the console of ``drift-edge profile`` and the report's section
"Why int8 buys N x here" use the same builders."""
from __future__ import annotations

from collections.abc import Callable

from ..mdtable import console, markdown

GROUP_COLUMNS = ["layer group", "fp32 ms", "int8 ms", "speed-up", "int8 share", "int8 ran", "int8 kernel",
                 "% int8 peak", "SQNR dB", "flags"]


def _f(v, fmt="{:.2f}") -> str | None:
    return None if v is None else fmt.format(v)


def _ran(precisions: dict) -> str | None:
    if not precisions:
        return None
    return ", ".join(f"{k} x{n}" for k, n in sorted(precisions.items(), key=lambda kv: -kv[1]))


def _kernel(kernels: dict) -> str | None:
    if not kernels:
        return None
    top = sorted(kernels.items(), key=lambda kv: -kv[1])
    return top[0][0] + (f" (+{len(top) - 1})" if len(top) > 1 else "")


def group_rows(c: dict) -> list[list]:
    rows = [[g["group"], _f(g["fp32_ms"]), _f(g["int8_ms"]), _f(g["speedup"], "{:.2f}x"),
             _f(None if g["int8_share"] is None else 100 * g["int8_share"], "{:.1f} %"), _ran(g["int8_precisions"]),
             _kernel(g["int8_kernels"]),
             _f(None if g["int8_peak_fraction"] is None else 100 * g["int8_peak_fraction"], "{:.0f} %"),
             _f(g["sqnr_db"], "{:.1f}"), ", ".join(g["flags"]) or None] for g in c["groups"]]
    rows.append(["total (per-node sum)", _f(c["fp32_ms"]), _f(c["int8_ms"]), _f(c["speedup"], "{:.2f}x"),
                 "100.0 %", None, None, None, None, None])
    return rows


def why_lines(c: dict) -> list[str]:
    """The sentences of one comparison: what int8 buys, what the peak allows, which groups explain
    the gap, which layers stayed float."""
    out = []
    bench = c.get("bench_speedup")
    out.append(f"int8 buys {c['speedup']:.2f}x by the per-layer sum"
               + (f" ({bench:.2f}x by bench p50 in the same processes)" if bench else "")
               + f": {c['fp32_ms']:.2f} ms in fp32, {c['int8_ms']:.2f} ms in int8.")
    if c.get("peak_allowed_speedup"):
        src = c.get("peak_sources") or {}
        def where(k):
            return f" ({src[k]})" if src.get(k) else ""
        out.append(f"The best int8 rate this host reached in this run, {c['peak_int8_gflops_per_s']:.0f} GFLOP/s"
                   f"{where('int8')}, is {c['peak_allowed_speedup']:.2f}x its best fp32 rate, "
                   f"{c['peak_fp32_gflops_per_s']:.0f} GFLOP/s{where('fp32')}: at fp32's efficiency every "
                   "layer would be that much faster in int8.")
    if c.get("gap_groups"):
        parts = [f"{g['group']} ({g['excess_ms']:.2f} ms over its peak-scaled time, "
                 f"{100 * (g['share_of_gap'] or 0):.0f} % of the gap)" for g in c["gap_groups"]]
        out.append("Most of the gap: " + "; ".join(parts) + ".")
    out.append("Most int8 time: " + ", ".join(c.get("top_int8") or []) + ".")
    if c.get("float_layers"):
        fl = "; ".join(f"{f['group']}: {', '.join(f['layers'])} ({f['int8_ms']:.2f} ms)" for f in c["float_layers"])
        out.append(f"Still in float in the int8 model: {fl}.")
    else:
        out.append("Every convolution and linear layer ran in int8.")
    if c.get("latency_note"):
        out.append(f"{c['runtime']}: {c['latency_note']}: what int8 buys on the target is measured there.")
    return out


def variant_rows(doc: dict) -> list[list]:
    from ..catalog import is_emulated_note
    return [[p["arch"], p["runtime"], p["precision"], p["threads"], _f(p["bench_p50_ms"]),
             _f(p["node_sum_p50_ms"]), _f(None if p["node_sum_vs_bench"] is None else 100 * p["node_sum_vs_bench"],
                                          "{:.0f} %"),
             _f(None if p["profiler_overhead"] is None else 100 * p["profiler_overhead"], "{:+.0f} %"),
             _f(None if p["mapped_share"] is None else 100 * p["mapped_share"], "{:.0f} %"),
             None if not p.get("census_check") else ("agree" if p["census_check"]["agree"] else "DIFFER"),
             ("EMULATED" if is_emulated_note(p.get("latency_note")) else "OFF-TARGET") if p.get("latency_note") else None]
            for p in doc["profiles"]]


VARIANT_COLUMNS = ["arch", "runtime", "precision", "threads", "bench p50 ms", "node sum ms", "sum / p50",
                   "profiler overhead", "mapped", "census", "flags"]


def across_columns(a: dict) -> list[str]:
    return (["layer group"] + [f"{rt} ms" for rt in a["runtimes"]]
            + [f"{rt} % peak" for rt in a["runtimes"]])


def across_rows(a: dict) -> list[list]:
    rows = [[g["group"], *[_f(g["ms"].get(rt)) for rt in a["runtimes"]],
             *[_f(None if g["peak_fraction"].get(rt) is None else 100 * g["peak_fraction"][rt], "{:.0f} %")
               for rt in a["runtimes"]]] for g in a["groups"]]
    rows.append(["total (per-node sum)", *[_f(sum(g["ms"].get(rt, 0.0) for g in a["groups"])) for rt in a["runtimes"]],
                 *[None] * len(a["runtimes"])])
    return rows


def across_lines(a: dict) -> list[str]:
    """The sentences of one runtime-by-runtime comparison: how much slower each runtime is than
    the fastest, where the time goes, and at what rate its multiply-adds run."""
    out = []
    for s in a["slower"]:
        head = (f"{s['runtime']} {a['precision']} takes {s['vs_fastest']:.2f}x {a['fastest']}'s time by bench p50 "
                f"({s['bench_p50_ms']:.2f} vs {a['fastest_bench_p50_ms']:.2f} ms)" if s.get("vs_fastest")
                else f"{s['runtime']} {a['precision']} against {a['fastest']}")
        rate = ""
        if s.get("compute_gflops_per_s") and s.get("fastest_compute_gflops_per_s"):
            rate = (f"; its convolutions and linear layers take {s['compute_ms']:.2f} ms against "
                    f"{s['fastest_compute_ms']:.2f} ms ({s['compute_gflops_per_s']:.0f} against "
                    f"{s['fastest_compute_gflops_per_s']:.0f} GFLOP/s")
            if a.get("peak_gflops_per_s"):
                rate += f", {100 * s['compute_gflops_per_s'] / a['peak_gflops_per_s']:.0f} % against " \
                        f"{100 * s['fastest_compute_gflops_per_s'] / a['peak_gflops_per_s']:.0f} % of the host's best rate"
            rate += ")"
        where = ("; most of the difference: " + "; ".join(
            f"{g['group']} (+{g['excess_ms']:.2f} ms, {100 * (g['share'] or 0):.0f} %)" for g in s["groups"])
                 if s["groups"] else "")
        out.append(head + rate + where + ".")
        note = a.get("latency_notes", {}).get(s["runtime"])
        if note:
            out.append(f"{s['runtime']}: {note}: this says how its x86 kernels compare here, not what it does on "
                       "the target.")
    return out


def render(doc: dict, fmt: Callable = console) -> str:
    """Every table of a profile document, ``fmt`` :func:`console` or :func:`markdown`."""
    parts = [fmt(VARIANT_COLUMNS, variant_rows(doc))]
    for c in doc["comparisons"]:
        parts.append(f"\n{c['arch']} {c['runtime']} fp32 vs {c['int8_precision']}, {c['threads']} thread(s)")
        parts.append(fmt(GROUP_COLUMNS, group_rows(c)))
        parts += [f"- {line}" for line in why_lines(c)]
    for a in doc.get("across", []):
        parts.append(f"\n{a['arch']} {a['precision']}, {a['threads']} thread(s), runtime by runtime")
        parts.append(fmt(across_columns(a), across_rows(a)))
        parts += [f"- {line}" for line in across_lines(a)]
    for s in doc.get("skipped", []):
        parts.append(f"skipped {s['arch']} {s['runtime']}:{s['precision']}: {s['reason']}")
    for s in doc.get("failed", []):
        parts.append(f"FAILED {s['arch']} {s['runtime']}:{s['precision']} @{s['threads']}: {s['error']}")
    return "\n".join(parts)


def render_markdown(doc: dict) -> str:
    return render(doc, lambda cols, rows: markdown(cols, rows))
