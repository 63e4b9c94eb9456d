"""The report's first screen and its PyTorch advice, computed from the measurements.

- :func:`int8_summary`: per host and preset, for each architecture and measured thread count,
  the fastest deployable int8 variant against its own runtime's fp32 and against ONNX Runtime
  fp32 (ratios of p50s measured in the same run at the same thread count), with the accuracy it
  keeps on trained weights; a random-init preset is labelled latency only.
- :func:`pytorch_advice`: TorchScript against pt2 (AOTInductor) at fp32 and int8 where both were
  measured, and which of the two PyTorch artifacts to deploy and why; how to get pt2 when it was
  not exported.

Both return plain data (rows as dicts, for results.json) beside the report section.
"""
from __future__ import annotations

import math

from . import accuracy as acc
from .document import Markup
from .document import Section
from .document import Table
from .formatting import fmt_ms, fmt_x, status_label
from .variants import MeasuredVariant, index, p50_at, p50_of, thread_counts

LATENCY_ONLY = "LATENCY ONLY (random-init weights)"
#: pt2 is deployed over TorchScript unless TorchScript is more than this much faster (p50 ratio)
PT2_SLOWER_OK = 1.10
TORCHSCRIPT_DEPRECATION = ("TorchScript (torch.jit.trace/freeze/save) is deprecated in torch 2.13, and its int8 path "
                           "(torch.ao.quantization, quantized tensors) \"will be removed in a future PyTorch release\"")
PT2_TERMS = ("pt2 (torch.export + AOTInductor; int8 via PT2E in torchao) is PyTorch's supported deploy path; the "
             "package is compiled for the exporting CPU's vector ISA and for one thread count, and its export needs "
             "a C++ compiler")


def _groups(variants: list[MeasuredVariant]) -> dict[tuple, list[MeasuredVariant]]:
    out: dict[tuple, list[MeasuredVariant]] = {}
    for v in variants:
        out.setdefault((v.host, v.preset), []).append(v)
    return out


def _archs(vs: list[MeasuredVariant]) -> list[str]:
    seen: list[str] = []
    for v in vs:
        if v.arch not in seen:
            seen.append(v.arch)
    return seen


def _p50(v: MeasuredVariant, t: int) -> float | None:
    return p50_of(v.by_threads.get(t), ok_only=False)


def preset_weights(vs: list[MeasuredVariant]) -> str:
    """``random-init`` when any variant of the preset is untrained, ``trained`` when all are."""
    w = {v.weights for v in vs}
    return "random-init" if "random-init" in w else ("trained" if w == {"trained"} else "unknown")


# ---------------------------------------------------------------- what int8 buys
def int8_rows(vs: list[MeasuredVariant]) -> list[dict]:
    """One row per (arch, thread count) of one host and preset."""
    idx = index(vs)
    rows = []
    for arch in _archs(vs):
        mine = [v for v in vs if v.arch == arch]
        for t in thread_counts(mine):
            int8 = [(v, _p50(v, t)) for v in mine if v.precision.startswith("int8") and _p50(v, t) is not None
                    and not v.latency_note]          # an off-target latency (ExecuTorch on x86) is never the pick
            ok = sorted(((v, p) for v, p in int8 if v.status == "ok"), key=lambda vp: vp[1])
            best = ok[0] if ok else None
            bar = best[1] if best else math.inf
            passed = sorted(((v, p) for v, p in int8 if v.status != "ok" and p < bar), key=lambda vp: vp[1])
            host, preset = mine[0].host, mine[0].preset
            ort = p50_at(idx, host, preset, arch, "onnxruntime", "fp32", t)
            own = p50_at(idx, host, preset, arch, best[0].runtime, "fp32", t) if best else None
            r = best[0].by_threads[t] if best else None
            rows.append({"arch": arch, "threads": t, "variant": best[0].label if best else None,
                         "runtime": best[0].runtime if best else None,
                         "precision": best[0].precision if best else None,
                         "p50_ms": best[1] if best else None, "own_fp32_ms": own, "ort_fp32_ms": ort,
                         "vs_own_fp32": own / best[1] if best and own else None,
                         "vs_ort_fp32": ort / best[1] if best and ort else None,
                         "oversubscribed": bool(r and r.get("oversubscribed")),
                         "noisy": bool(r and r.get("noisy")),
                         "random_init": acc.is_random(best[0]) if best else any(acc.is_random(v) for v in mine),
                         "drop_pts": acc.drop_pts(best[0]) if best else None,
                         "drop_ci_pts": acc.drop_ci(best[0]) if best else None,
                         "kept": acc.kept(best[0]) if best else None,
                         "_variant": best[0] if best else None,
                         "passed_over": [{"variant": v.label, "p50_ms": p, "status": v.status, "why": acc.why_not(v)}
                                         for v, p in passed]})
    return rows


def _range(xs: list[float]) -> str:
    xs = sorted(xs)
    return fmt_x(xs[0]) if len(xs) == 1 or abs(xs[-1] - xs[0]) < 0.005 else f"{fmt_x(xs[0])}-{fmt_x(xs[-1])}"


def int8_summary(variants: list[MeasuredVariant]) -> tuple[Section, list[dict]]:
    """The "What int8 buys" section (tables per host and preset) and its rows."""
    sec = Section("What int8 buys", anchor="int8")
    multi_host = len({v.host for v in variants}) > 1
    data = []
    for (host, preset), vs in _groups(variants).items():
        rows = int8_rows(vs)
        if not rows:
            continue
        weights = preset_weights(vs)
        rnd = weights == "random-init"
        label = LATENCY_ONLY if rnd else ("trained weights" if weights == "trained" else "weights unknown")
        where = f"preset {preset}" + (f" on {host}" if multi_host else "")
        body, classes = [], []
        for r in rows:
            flag = " (oversubscribed)" if r["oversubscribed"] else (" ~" if r["noisy"] else "")
            if r["variant"] is None:
                why = "; ".join(f"{p['variant']} {fmt_ms(p['p50_ms'])} ms: {p['why']}" for p in r["passed_over"])
                body.append([r["arch"], str(r["threads"]), "no deployable int8 variant", "—", "—", "—",
                             "—" if not rnd else "latency only (random-init)", why or "no int8 variant measured"])
                classes.append("fail")
                continue
            kept = "latency only (random-init weights)" if r["random_init"] else r["kept"]
            passed = "; ".join(f"{p['variant']} {fmt_ms(p['p50_ms'])} ms: {p['why']}" for p in r["passed_over"])
            body.append([r["arch"], str(r["threads"]) + flag, r["variant"], fmt_ms(r["p50_ms"]),
                         fmt_x(r["vs_own_fp32"]), fmt_x(r["vs_ort_fp32"]), kept, passed or "—"])
            classes.append("noisy" if (r["oversubscribed"] or r["noisy"]) else "ok")
        sec.tables.append(Table(
            f"What int8 buys: {where} — {label}",
            ["arch", "threads", "fastest deployable int8", "p50 (ms)", "vs its fp32 (same runtime)",
             "vs ONNX Runtime fp32", "accuracy kept (drop vs fp32 [95 % CI])", "faster int8, not deployable"],
            body, classes,
            ("Random-init weights: these are latency figures only; no accuracy can be judged. " if rnd else "")
            + "Fastest int8 variant whose status is ok at each measured thread count; speed-ups are p50 ratios "
              "measured in the same run at the same thread count (above 1 is faster)."))
        good = [r for r in rows if r["variant"] is not None and not r["oversubscribed"]]
        ort = [r["vs_ort_fp32"] for r in good if r["vs_ort_fp32"]]
        own = [r["vs_own_fp32"] for r in good if r["vs_own_fp32"]]
        if good:
            txt = (f"{where}, {label}: the fastest deployable int8 variant is "
                   + (f"{_range(ort)} the speed of ONNX Runtime fp32" if ort else "not compared with ONNX Runtime fp32 "
                      "(not measured)")
                   + (f" and {_range(own)} that of its own runtime's fp32" if own else "")
                   + f", over {len({r['arch'] for r in good})} architecture(s) at "
                   f"{', '.join(map(str, sorted({r['threads'] for r in good})))} thread(s)")
            if rnd:
                txt += "; accuracy not judged"
            else:
                drops = [(r["drop_pts"], r) for r in good if r["drop_pts"] is not None]
                if drops:
                    d, r = max(drops, key=lambda x: x[0])
                    ci = r["drop_ci_pts"]
                    txt += (f"; the largest accuracy drop among them is {d:+.2f} pts"
                            + (f" [{ci[0]:+.2f}, {ci[1]:+.2f}]" if ci else "") + f" ({r['arch']} {r['variant']})")
            sec.bullets.append(txt)
        else:
            sec.bullets.append(f"{where}, {label}: no deployable int8 variant was measured")
        data += [{"host": host, "preset": preset, "weights": weights,
                  **{k: v for k, v in r.items() if not k.startswith("_")}} for r in rows]
    sec.paragraphs.append("Where int8 pays, per preset: the fastest int8 variant that may be deployed (status ok) "
                          "against fp32 of the same runtime and against ONNX Runtime fp32. Faster int8 variants "
                          "whose accuracy is inconclusive or failed are shown, never recommended.")
    return sec, data


# ---------------------------------------------------------------- which PyTorch artifact
def _pair_rows(vs: list[MeasuredVariant], precision: str) -> list[dict]:
    idx = index(vs)
    rows = []
    for arch in _archs(vs):
        host, preset = vs[0].host, vs[0].preset
        ts = idx.get((host, preset, arch, "torchscript", precision))
        pt = idx.get((host, preset, arch, "pt2", precision))
        if ts is None and pt is None:
            continue
        for t in sorted(set(ts.by_threads if ts else {}) | set(pt.by_threads if pt else {})):
            a, b = (_p50(ts, t) if ts else None), (_p50(pt, t) if pt else None)
            rows.append({"arch": arch, "precision": precision, "threads": t, "torchscript_ms": a, "pt2_ms": b,
                         "pt2_speedup": a / b if a and b else None,
                         "torchscript_status": ts.status if ts else None, "pt2_status": pt.status if pt else None,
                         "_ts": ts, "_pt": pt})
    return rows


def _geo(xs: list[float]) -> float:
    return math.exp(sum(math.log(x) for x in xs) / len(xs))


def _decide(rows: list[dict], precision: str) -> dict:
    """Which PyTorch artifact to deploy at one precision, from the paired measurements."""
    name = "fp32" if precision == "fp32" else "int8 (static)"
    pairs = [r for r in rows if r["pt2_speedup"] is not None]
    has_ts = any(r["torchscript_ms"] is not None for r in rows)
    has_pt = any(r["pt2_ms"] is not None for r in rows)
    pts = [r["_pt"] for r in rows if r["_pt"] is not None]
    tss = [r["_ts"] for r in rows if r["_ts"] is not None]
    pt_ok = bool(pts) and all(v.status == "ok" for v in pts)
    ts_ok = bool(tss) and all(v.status == "ok" for v in tss)
    out = {"precision": precision, "choice": None, "pt2_speedup_geomean": None, "n_pairs": len(pairs)}
    if not has_pt:
        out["text"] = (f"{name}: pt2 was not measured; TorchScript is the only PyTorch artifact here, and it is "
                       "deprecated.")
        out["choice"] = "torchscript" if ts_ok else None
        return out
    if not has_ts:
        out["choice"] = "pt2" if pt_ok else None
        out["text"] = f"{name}: only pt2 was measured" + ("; deploy it." if pt_ok else
                                                          f", and not every pt2 variant is ok: {_whys(pts)}.")
        return out
    kept_pt = "; ".join(sorted({f"{v.arch}: {acc.kept(v)}" for v in pts})) if precision != "fp32" else ""
    kept_ts = "; ".join(sorted({f"{v.arch}: {acc.kept(v)}" for v in tss})) if precision != "fp32" else ""
    if pairs:
        g = _geo([r["pt2_speedup"] for r in pairs])
        out["pt2_speedup_geomean"] = g
        speed = (f"pt2 runs at {fmt_x(g)} TorchScript's speed (geometric mean of {len(pairs)} p50 ratio(s) measured in "
                 f"the same run at the same thread counts" + (f", {_range([r['pt2_speedup'] for r in pairs])})"
                                                              if len(pairs) > 1 else ")"))
    else:
        g, speed = None, "the two were never measured at the same thread count"
    if pt_ok and (not ts_ok or g is None or g >= 1 / PT2_SLOWER_OK):
        out["choice"] = "pt2"
        why = [speed]
        if not ts_ok:
            why.append(f"TorchScript is not ok ({_whys(tss)})")
        if kept_pt:
            why.append(f"pt2 keeps: {kept_pt}")
        why.append("TorchScript is deprecated in torch 2.13")
        out["text"] = f"{name}: deploy pt2 — " + "; ".join(why) + "."
    elif ts_ok and g is not None and g < 1 / PT2_SLOWER_OK:
        out["choice"] = "torchscript"
        out["text"] = (f"{name}: deploy TorchScript for now — it is {fmt_x(1 / g)} faster than pt2 here ({speed})"
                       + (f"; TorchScript keeps: {kept_ts}" if kept_ts else "")
                       + "; but it is deprecated in torch 2.13: re-measure pt2 with each torch release and move "
                         "when it is within 10 %.")
    elif ts_ok:
        out["choice"] = "torchscript"
        out["text"] = (f"{name}: deploy TorchScript — pt2 is not ok ({_whys(pts)}); {speed}. "
                       "TorchScript is deprecated: fix the pt2 export.")
    else:
        out["text"] = f"{name}: neither is deployable — TorchScript: {_whys(tss)}; pt2: {_whys(pts)}."
    return out


def _whys(vs: list[MeasuredVariant]) -> str:
    bad = [v for v in vs if v.status != "ok"]
    return "; ".join(sorted({f"{v.arch} {acc.why_not(v)}" for v in bad})) or "ok"


def pytorch_advice(variants: list[MeasuredVariant]) -> tuple[Section, list[dict]]:
    """The "Which PyTorch artifact to deploy" section and its decisions (per host and preset)."""
    sec = Section("Which PyTorch artifact to deploy", anchor="pytorch")
    multi_host = len({v.host for v in variants}) > 1
    data = []
    sec.paragraphs.append(f"{TORCHSCRIPT_DEPRECATION}. {PT2_TERMS}. pt2 is deployed unless TorchScript is more "
                          f"than {round(100 * (PT2_SLOWER_OK - 1))} % faster in the same run, and only a variant whose "
                          "status is ok.")
    for (host, preset), vs in _groups(variants).items():
        where = f"preset {preset}" + (f" on {host}" if multi_host else "")
        if not any(v.runtime in ("torchscript", "pt2") for v in vs):
            continue
        if not any(v.runtime == "pt2" for v in vs):
            sec.bullets.append(Markup(
                "{where}: pt2 was not exported, so only TorchScript (deprecated) was measured. Get it with "
                "`drift-edge export --preset {preset} --formats torchscript,onnx,openvino,pt2` on the target CPU (or "
                "an ISA twin), with a C++ compiler installed and the deploy thread count set, then bench it."
            ).format(where=where, preset=preset))
            data.append({"host": host, "preset": preset, "pt2_exported": False, "decisions": []})
            continue
        rows_all = []
        decisions = []
        for precision in ("fp32", "int8-static"):
            rows = _pair_rows(vs, precision)
            if not rows:
                continue
            rows_all += rows
            d = _decide(rows, precision)
            decisions.append(d)
            sec.bullets.append(f"{where}: {d['text']}")
        pts = [v for v in vs if v.runtime == "pt2"]
        isa = sorted({v.cpu_isa for v in pts if v.cpu_isa})
        ct = sorted({v.compiled_for_threads for v in pts if v.compiled_for_threads is not None})
        cs = [v.compile_s for v in pts if v.compile_s is not None]
        facts = []
        if isa:
            facts.append(f"compiled for ISA {', '.join(isa)}")
        if ct:
            facts.append(f"for {', '.join(map(str, ct))} thread(s)")
        if cs:
            span = f"{min(cs):.0f}" if round(min(cs)) == round(max(cs)) else f"{min(cs):.0f}-{max(cs):.0f}"
            facts.append(f"compile {span} s per package")
        if facts:
            sec.bullets.append(f"{where}: the pt2 packages here are " + ", ".join(facts)
                               + ": export on the deploy CPU with the deploy thread count.")
        body = []
        for r in rows_all:
            pt = r["_pt"]
            note = ""
            if pt is not None and pt.compiled_for_threads is not None and pt.compiled_for_threads != r["threads"]:
                note = f"pt2 compiled for {pt.compiled_for_threads}t"
            body.append([r["arch"], r["precision"], str(r["threads"]), fmt_ms(r["torchscript_ms"]), fmt_ms(r["pt2_ms"]),
                         fmt_x(r["pt2_speedup"]),
                         status_label(r["torchscript_status"]) if r["torchscript_status"] else "not exported",
                         status_label(r["pt2_status"]) if r["pt2_status"] else "not exported",
                         acc.kept(r["_ts"]) if r["_ts"] is not None and r["precision"] != "fp32" else "—",
                         acc.kept(pt) if pt is not None and r["precision"] != "fp32" else "—", note or "—"])
        if body:
            sec.tables.append(Table(f"TorchScript against pt2: {where}",
                                    ["arch", "precision", "threads", "TorchScript p50 (ms)", "pt2 p50 (ms)",
                                     "pt2 speed-up over TorchScript", "TorchScript status", "pt2 status",
                                     "TorchScript keeps", "pt2 keeps", "note"], body,
                                    note="Ratios of p50s measured in the same run at the same thread count."))
        data.append({"host": host, "preset": preset, "pt2_exported": True,
                     "decisions": decisions,
                     "rows": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows_all]})
    if not sec.bullets:
        sec.bullets.append("Neither TorchScript nor pt2 was measured: no PyTorch artifact to compare.")
    return sec, data
