"""fp32 against int8, layer group by layer group, and why int8 buys what it buys on this host.

For one architecture, runtime and thread count: each group's fp32 and int8 time (ms, the median
per run of its nodes), the speed-up, its share of the int8 total, the precision and kernels its
convolutions ran, what it spends in reorders and quantise/dequantise nodes, its float compute
layers and (ONNX Runtime) the SQNR of its output.

The host's int8 peak (the best rate it reached in the same run: drift_edge.bench.gemm's GEMM
calibration, or a profiled layer group where a convolution kernel beat it) bounds what int8 can buy:
at the same efficiency as fp32, a group would take ``fp32_ms * peak_fp32 / peak_int8``. What a
group spends above that is its share of the gap between the measured speed-up and the one the
peak allows; the three largest shares are the groups that explain the gap.
"""
from __future__ import annotations

from .layers import group_key

#: a group gets flags when it spends this share of its int8 time in reorders / quantise nodes
FLAG_SHARE = 0.10


def gflops_per_s(macs, ms) -> float | None:
    """The rate of ``macs`` multiply-adds done in ``ms`` milliseconds, in GFLOP/s (2 FLOPs each);
    None without both."""
    return 2 * macs / (ms / 1e3) / 1e9 if macs and ms else None


def _peak(peaks: dict | None, precision: str) -> float | None:
    p = (peaks or {}).get(precision) or {}
    v = p.get("gflops_per_s")
    return float(v) if isinstance(v, (int, float)) and v > 0 else None


def flags(g: dict) -> list[str]:
    out = []
    if g["float_compute"]:
        out.append(f"float island x{len(g['float_compute'])}")
    if g["ms"] and g["reorder_ms"] / g["ms"] >= FLAG_SHARE:
        out.append("reorders")
    if g["ms"] and g["qdq_ms"] / g["ms"] >= FLAG_SHARE:
        out.append("Q/DQ")
    if g.get("fused"):
        out.append(f"{g['fused']} ops fused")
    return out


def compare(fp32: dict, int8: dict, peaks: dict | None = None, sqnr: dict | None = None) -> dict:
    """The group table and the gap analysis of one (arch, runtime, threads)."""
    pf, pi = _peak(peaks, "fp32"), _peak(peaks, "int8")
    scale = pf / pi if pf and pi else None
    total_f = sum(g["ms"] for g in fp32["groups"].values())
    total_i = sum(g["ms"] for g in int8["groups"].values())
    sq = (sqnr or {}).get("layers", {})
    rows = []
    for name in sorted(set(fp32["groups"]) | set(int8["groups"]), key=group_key):
        f, i = fp32["groups"].get(name), int8["groups"].get(name)
        f_ms, i_ms = (f or {}).get("ms", 0.0), (i or {}).get("ms", 0.0)
        floor = f_ms * scale if scale is not None else None
        group_sq = [v["sqnr_db"] for k, v in sq.items() if k == name or k.startswith(name + " ")]
        achieved = gflops_per_s(i["macs"], i["compute_ms"]) if i else None
        rows.append({
            "group": name, "fp32_ms": f_ms, "int8_ms": i_ms, "speedup": (f_ms / i_ms) if i_ms else None,
            "int8_share": i_ms / total_i if total_i else None,
            "int8_precisions": (i or {}).get("precisions", {}), "int8_kernels": (i or {}).get("kernels", {}),
            "fp32_kernels": (f or {}).get("kernels", {}),
            "reorder_ms": (i or {}).get("reorder_ms", 0.0), "qdq_ms": (i or {}).get("qdq_ms", 0.0),
            "float_compute": (i or {}).get("float_compute", []), "macs": (i or f or {}).get("macs", 0),
            "int8_gflops_per_s": achieved, "int8_peak_fraction": achieved / pi if achieved and pi else None,
            "peak_floor_ms": floor, "excess_ms": (i_ms - floor) if floor is not None else None,
            "sqnr_db": group_sq[-1] if group_sq else None, "flags": flags(i) if i else [],
        })
    gap = [r for r in rows if (r["excess_ms"] or 0) > 0]
    gap.sort(key=lambda r: -r["excess_ms"])
    excess_total = sum(r["excess_ms"] for r in gap)
    float_layers = [{"group": r["group"], "layers": r["float_compute"], "int8_ms": r["int8_ms"]}
                    for r in rows if r["float_compute"]]
    return {
        "arch": fp32["arch"], "runtime": fp32["runtime"], "threads": fp32["threads"],
        "int8_precision": int8["precision"], "latency_note": int8.get("latency_note"),
        "fp32_ms": total_f, "int8_ms": total_i, "speedup": (total_f / total_i) if total_i else None,
        "bench_speedup": (fp32["bench_p50_ms"] / int8["bench_p50_ms"])
        if fp32.get("bench_p50_ms") and int8.get("bench_p50_ms") else None,
        "peak_fp32_gflops_per_s": pf, "peak_int8_gflops_per_s": pi,
        "peak_allowed_speedup": (pi / pf) if pf and pi else None,
        "peak_sources": {k: (peaks or {}).get(k, {}).get("source") for k in ("fp32", "int8")},
        "groups": rows,
        "top_int8": [r["group"] for r in sorted(rows, key=lambda r: -r["int8_ms"])[:3]],
        "gap_groups": [{"group": r["group"], "excess_ms": r["excess_ms"],
                        "share_of_gap": r["excess_ms"] / excess_total if excess_total else None} for r in gap[:3]],
        "float_layers": float_layers,
        "sqnr_samples": (sqnr or {}).get("n_samples"),
    }


def across(profiles: list[dict], peaks: dict | None = None) -> list[dict]:
    """The same model and precision on each runtime profiled, layer group by layer group: per
    (arch, precision, threads) with two runtimes or more, each group's ms and compute rate per
    runtime against the fastest runtime (by bench p50), and the groups where the others lose
    most. This answers "why is runtime A slower than runtime B on this model" from one run.
    ``peaks``: per thread count (int), the host's effective peaks (``run.effective_peaks``)."""
    out = []
    keys = sorted({(p["arch"], p["precision"], p["threads"]) for p in profiles})
    for arch, precision, threads in keys:
        ps = [p for p in profiles if (p["arch"], p["precision"], p["threads"]) == (arch, precision, threads)]
        if len({p["runtime"] for p in ps}) < 2:
            continue
        ps.sort(key=lambda p: (p.get("bench_p50_ms") or float("inf"), p["runtime"]))
        ref = ps[0]
        peak = _peak((peaks or {}).get(threads), "int8" if precision.startswith("int8") else precision)
        names = sorted({g for p in ps for g in p["groups"]}, key=group_key)
        # a group's multiply-adds are the model's, whatever runs it: the most any runtime's profile
        # attributed (one that renames fused convolutions past recognition attributes fewer)
        macs = {n: max((p["groups"].get(n) or {}).get("macs", 0) for p in ps) for n in names}
        rows = []
        for name in names:
            ms, rate = {}, {}
            for p in ps:
                g = p["groups"].get(name)
                ms[p["runtime"]] = (g or {}).get("ms", 0.0)
                r = gflops_per_s(macs[name], g["compute_ms"]) if g else None
                rate[p["runtime"]] = r / peak if r and peak else None
            rows.append({"group": name, "ms": ms, "peak_fraction": rate,
                         "excess_ms": {rt: ms[rt] - ms[ref["runtime"]] for rt in ms if rt != ref["runtime"]}})
        compute = {p["runtime"]: sum(g["compute_ms"] for g in p["groups"].values()) for p in ps}
        total_macs = sum(macs.values())
        slower = []
        for p in ps[1:]:
            top = sorted(rows, key=lambda r: -r["excess_ms"][p["runtime"]])[:3]
            total = sum(max(0.0, r["excess_ms"][p["runtime"]]) for r in rows)
            slower.append({
                "runtime": p["runtime"], "bench_p50_ms": p.get("bench_p50_ms"),
                "vs_fastest": (p["bench_p50_ms"] / ref["bench_p50_ms"])
                if p.get("bench_p50_ms") and ref.get("bench_p50_ms") else None,
                "node_sum_ms": p.get("node_sum_p50_ms"),
                "compute_ms": compute[p["runtime"]], "fastest_compute_ms": compute[ref["runtime"]],
                "compute_gflops_per_s": gflops_per_s(total_macs, compute[p["runtime"]]),
                "fastest_compute_gflops_per_s": gflops_per_s(total_macs, compute[ref["runtime"]]),
                "groups": [{"group": r["group"], "excess_ms": r["excess_ms"][p["runtime"]],
                            "share": r["excess_ms"][p["runtime"]] / total if total else None}
                           for r in top if r["excess_ms"][p["runtime"]] > 0]})
        out.append({"arch": arch, "precision": precision, "threads": threads, "fastest": ref["runtime"],
                    "fastest_bench_p50_ms": ref.get("bench_p50_ms"), "runtimes": [p["runtime"] for p in ps],
                    "latency_notes": {p["runtime"]: p["latency_note"] for p in ps if p.get("latency_note")},
                    "peak_gflops_per_s": peak, "groups": rows, "slower": slower})
    return out
