"""The report's tables, built from :class:`~drift_edge.report.variants.MeasuredVariant` rows:
latency per architecture, retention, rankings, thread scaling, published figures, hosts, and what
each variant runs and what to watch. Each is a :class:`~drift_edge.report.document.Table`."""
from __future__ import annotations

from ..models import PUBLISHED
from . import accuracy as acc
from .document import Table
from .formatting import fmt_bytes, fmt_ms, fmt_num, fmt_pct, fmt_share, fmt_x, status_label
from .variants import MeasuredVariant, is_measured, is_timed, thread_counts

PUBLISHED_LABEL = f"published, {PUBLISHED.get('cpu', 'Intel i7-10700')}, not measured here"


# ---------------------------------------------------------------- what runs, and what to watch
def executes(v: MeasuredVariant) -> str:
    """The precision the runtime reports it executes (OpenVINO: its runtime precisions; bf16 on
    AMX/AVX512-BF16 hosts is bf16, never called fp32); for the other runtimes what the artifact is."""
    ex = v.execution_precision
    if ex is None:
        return "not reported" if v.runtime == "openvino" else v.precision
    ex = {"f32": "fp32", "f16": "fp16"}.get(ex, ex)
    if ex == "int8" and v.int8_float_precision:
        ex += f" (float parts {v.int8_float_precision})"
    return ex


def precision_mismatch(v: MeasuredVariant) -> str | None:
    """What the runtime executes when it is not what the variant is labelled (bf16 under an fp32
    label, or an int8 graph that runs in float), else None."""
    ex = v.execution_precision
    if ex is None:
        return None
    e = {"f32": "fp32"}.get(ex, ex)
    if e == v.precision or (e == "int8" and v.precision.startswith("int8")):
        return None
    return f"labelled {v.precision}, executes {e}"


def overhead(r: dict) -> str:
    """What Classifier.predict adds to the bare runtime call (p50 - bare p50), ms and share."""
    p50, bare = r.get("p50_ms"), r.get("bare_p50_ms")
    oh = r.get("overhead_ms")
    if not isinstance(oh, (int, float)) and isinstance(p50, (int, float)) and isinstance(bare, (int, float)):
        oh = p50 - bare
    if not isinstance(oh, (int, float)):
        return "—"
    share = f" ({100 * oh / p50:.0f} %)" if isinstance(p50, (int, float)) and p50 > 0 else ""
    return f"{fmt_ms(oh)} ms{share}"


def thread_mismatch(v: MeasuredVariant) -> list[int]:
    """pt2: the measured thread counts other than the one the package was compiled for."""
    if v.runtime != "pt2" or v.compiled_for_threads is None:
        return []
    return sorted(t for t in v.by_threads if t != v.compiled_for_threads)


def warnings_of(v: MeasuredVariant) -> list[str]:
    """Deployment warnings of one variant: ONNX Runtime float convolutions its optimiser kept,
    a precision other than the label, a pt2 package run at a thread count it was not compiled for."""
    out = []
    if isinstance(v.float_conv_unexpected, int) and v.float_conv_unexpected > 0:
        out.append(f"{v.float_conv_unexpected} convolution(s) stay float in ONNX Runtime's optimised graph "
                   "(no fallback asked for them): int8 does not run where it should")
    mm = precision_mismatch(v)
    if mm:
        out.append(mm)
    tm = thread_mismatch(v)
    if tm:
        out.append(f"compiled for {v.compiled_for_threads} thread(s), measured at {', '.join(map(str, tm))}: "
                   "oneDNN may reorder weights on every call; compile for the deploy thread count")
    return out


def warnings_table(variants: list[MeasuredVariant]) -> Table | None:
    rows = [[v.host, v.preset, v.arch, v.label, w] for v in variants for w in warnings_of(v)]
    if not rows:
        return None
    return Table("Deployment warnings", ["host", "preset", "arch", "variant", "warning"], rows, ["fail"] * len(rows),
                 "From the export's census (ONNX Runtime float_conv_unexpected), the runtime's reported execution "
                 "precision and the pt2 package's compiled thread count.")


# ---------------------------------------------------------------- tables
def arch_tables(variants: list[MeasuredVariant]) -> list[Table]:
    """Per host and architecture: the runtime x precision matrix with what it executes, status,
    size, int8 MAC share, accuracy with its 95 % interval, the drop with its interval and McNemar
    p, the verdict, top-1 agreement, KL and cosine, p50 and p90 at each thread count, the predict
    overhead, throughput and peak RSS (at the fastest thread count), and warnings."""
    tables = []
    groups: dict[tuple, list[MeasuredVariant]] = {}
    for v in variants:
        groups.setdefault((v.host, v.preset, v.arch), []).append(v)
    multi_host = len({v.host for v in variants}) > 1
    for (host, preset, arch), vs in groups.items():
        threads = thread_counts(vs)
        rnd_all = all(acc.is_random(v) for v in vs)
        cols = ["runtime", "precision", "executes", "status", "size", "int8 MACs", "accuracy [95 % CI]",
                "drop vs fp32 [95 % CI], McNemar p", "verdict", "top-1 agr.", "KL", "cosine"]
        cols += [f"{t} thread{'s' if t != 1 else ''}: p50 / p90 (ms)" for t in threads]
        cols += ["predict overhead", "throughput (img/s)", "peak RSS (MB)", "notes"]
        rows, classes = [], []
        for v in vs:
            status = status_label(v.status)
            if v.error and v.status not in ("inconclusive", "failed-tolerance"):
                status += f" ({str(v.error).splitlines()[0][:80]})"
            rnd = acc.is_random(v)
            ret = v.retention or {}
            agr = ret.get("top1_agreement", v.top1_agreement)
            if v.reference:
                accuracy = "n/a (random)" if rnd else fmt_pct(v.accuracy, 2)
                drop = verdict = agr_s = "reference"
                kl = cos = "—"
            else:
                accuracy = "n/a (random)" if rnd else (acc.fmt_pct_ci(ret.get("accuracy", v.accuracy),
                                                                      ret.get("accuracy_ci")) if acc.judged(v)
                                                       else fmt_pct(v.accuracy, 2))
                drop = "n/a" if rnd else acc.fmt_drop(v, with_p=True)
                verdict = acc.verdict_label(v)
                agr_s, kl, cos = fmt_pct(agr, 2), acc.fmt_kl(ret.get("kl_mean")), acc.fmt_cos(ret.get("logit_cosine"))
            row = [v.runtime_label, v.precision, executes(v), status, fmt_bytes(v.bytes),
                   fmt_share(v.int8_mac_share), accuracy, drop, verdict, agr_s, kl, cos]
            noisy = False
            for t in threads:
                r = v.by_threads.get(t)
                if r is None or not is_timed(r):
                    row.append("—" if r is None else str(r.get("status", "failed")))
                    continue
                flag = " ~" if (r.get("noisy") or r.get("oversubscribed")) else ""
                noisy = noisy or bool(flag)
                row.append(f"{fmt_ms(r['p50_ms'])} / {fmt_ms(r.get('p90_ms'))}{flag}")
            b = v.fastest_timed()
            if b:
                t, r = b
                oh, thr = overhead(r), fmt_num(r.get("throughput_ips"))
                row += [oh if oh == "—" else f"{oh} @{t}t", thr if thr == "—" else f"{thr} @{t}t",
                        fmt_num(r.get("peak_rss_mb"))]
            else:
                row += ["—", "—", "—"]
            notes = warnings_of(v)
            if v.runtime == "pt2" and v.compiled_for_threads is not None and not thread_mismatch(v):
                notes.append(f"compiled for {v.compiled_for_threads} thread(s)")
            row.append("; ".join(n.split(":")[0] for n in notes) or "—")
            rows.append(row)
            classes.append("ok" if v.status == "ok" else "fail")
            if noisy and classes[-1] == "ok":
                classes[-1] = "noisy"
        title = f"{arch} ({preset})" + (f" on {host}" if multi_host else "") + \
            (" — RANDOM-INIT WEIGHTS: agreement, KL and cosine only" if rnd_all else "")
        note = ("Accuracy and its 95 % Wilson interval on the export's held-out samples; drop = fp32 PyTorch "
                "accuracy minus the variant's on the same samples, in points (positive = a loss), with its paired "
                "95 % interval and the exact McNemar p; verdict against the export's tolerance: ok, inconclusive "
                "(beyond it but not significantly; n ≈ the samples that would decide) or failed tolerance. "
                "Executes: what the runtime reports it runs. '~' marks a noisy or oversubscribed measurement. "
                "Predict overhead = p50 of Classifier.predict minus the bare runtime call; it, throughput and peak "
                "RSS are at the fastest thread count.")
        if rnd_all:
            note = f"{acc.RANDOM_LABEL.capitalize()}. " + note
        tables.append(Table(title, cols, rows, classes, note))
    return tables


def retention_tables(variants: list[MeasuredVariant]) -> list[Table]:
    """The "Accuracy retention" section: per preset one table of every bf16/int8 variant (one row
    per arch, runtime, precision; retention is measured at export, not per host). Trained: n,
    accuracy [CI], fp32 accuracy, drop [CI], b/c, McNemar p, agreement, KL, cosine, verdict.
    Random-init: n, agreement, KL and cosine only, labelled."""
    seen: dict[tuple, MeasuredVariant] = {}
    for v in variants:
        if v.precision in acc.REDUCED and (v.preset, v.arch, v.runtime, v.precision) not in seen:
            seen[(v.preset, v.arch, v.runtime, v.precision)] = v
    by_preset: dict[tuple, list[MeasuredVariant]] = {}
    for (preset, *_), v in seen.items():
        by_preset.setdefault((preset, acc.is_random(v)), []).append(v)
    out = []
    for (preset, rnd), vs in sorted(by_preset.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        rows, classes = [], []
        for v in vs:
            ret = v.retention or {}
            agr = ret.get("top1_agreement", v.top1_agreement)
            n = ret.get("n")
            common = [v.arch, v.runtime_label, v.precision, str(n) if n is not None else "—"]
            if rnd:
                rows.append(common + [fmt_pct(agr, 2), acc.fmt_kl(ret.get("kl_mean")),
                                      acc.fmt_cos(ret.get("logit_cosine")), status_label(v.status)])
                classes.append("ok" if v.status == "ok" else "fail")
                continue
            counts = acc.judged(v)
            rows.append(common + [
                acc.fmt_pct_ci(ret.get("accuracy", v.accuracy), ret.get("accuracy_ci")),
                fmt_pct(ret.get("reference_accuracy"), 2) if counts else "—",
                acc.fmt_drop(v), f"{ret['b']} / {ret['c']}" if counts else "—",
                acc.fmt_p(ret.get("mcnemar_p")) if counts else "—", fmt_pct(agr, 2), acc.fmt_kl(ret.get("kl_mean")),
                acc.fmt_cos(ret.get("logit_cosine")), acc.verdict_label(v)])
            classes.append("ok" if acc.verdict(v) in ("ok", None) and v.status == "ok" else "fail")
        if rnd:
            out.append(Table(f"Accuracy retention: preset {preset} — {acc.RANDOM_LABEL.upper()}",
                             ["arch", "runtime", "precision", "n", "top-1 agreement", "KL(fp32 ‖ variant)",
                              "logit cosine", "status"], rows, classes,
                             "Random-init weights: the labels mean nothing, so no accuracy, drop or verdict is "
                             "shown; agreement with the fp32 model's top-1, mean KL divergence of the softmax "
                             "outputs and mean logit cosine say how closely the reduced precision follows fp32."))
        else:
            out.append(Table(f"Accuracy retention: preset {preset} (trained weights)",
                             ["arch", "runtime", "precision", "n", "accuracy [95 % CI]", "fp32 accuracy",
                              "drop pts [95 % CI]", "b / c", "McNemar p", "agreement", "KL", "cosine", "verdict"],
                             rows, classes,
                             "Both models on the same n held-out samples. b: fp32 right and the variant wrong; c: the "
                             "reverse. Drop = (b - c) / n in points (positive = a loss), 95 % interval by Newcombe's "
                             "paired method; McNemar: exact two-sided test of no change. Verdict at the export's "
                             "tolerance: ok (drop within it), failed tolerance (beyond it, significantly: the "
                             "interval above the tolerance and p < 0.05), inconclusive (beyond it, not "
                             "significantly; n ≈ the held-out samples at which the observed rates would decide)."))
    return out


def ranking_tables(variants: list[MeasuredVariant]) -> list[Table]:
    """Per host, preset and thread count: every (arch, runtime, precision) ranked by p50, with its
    speed-up over ONNX Runtime fp32 and over PyTorch eager fp32 of the same arch (same run, same
    threads) and the accuracy it keeps. The speed-ups are ratios of medians measured in one run."""
    out = []
    groups: dict[tuple, list[MeasuredVariant]] = {}
    for v in variants:
        groups.setdefault((v.host, v.preset), []).append(v)
    multi_host = len({v.host for v in variants}) > 1
    for (host, preset), vs in groups.items():
        for t in thread_counts(vs):
            rows, classes = [], []
            ref = {}
            for v in vs:
                r = v.by_threads.get(t)
                if r is not None and is_measured(r) and (v.runtime, v.precision) in (("onnxruntime", "fp32"),
                                                                                    ("torch", "fp32")):
                    ref[(v.arch, v.runtime)] = r["p50_ms"]
            timed = [(v, v.by_threads[t]) for v in vs if t in v.by_threads and is_timed(v.by_threads[t])]
            # a latency measured off its target CPU (ExecuTorch on x86) is shown after the ranked ones, unranked
            timed.sort(key=lambda vr: (bool(vr[0].latency_note), vr[1]["p50_ms"]))
            rank = 0
            for v, r in timed:
                rank += not v.latency_note
                ort, eager = ref.get((v.arch, "onnxruntime")), ref.get((v.arch, "torch"))
                rows.append(["—" if v.latency_note else str(rank), v.arch, v.label, executes(v),
                             f"{fmt_ms(r['p50_ms'])}{' ~' if r.get('noisy') else ''}",
                             fmt_x(ort / r["p50_ms"]) if ort else "—", fmt_x(eager / r["p50_ms"]) if eager else "—",
                             acc.kept(v), status_label(v.status)])
                classes.append("ok" if v.status == "ok" else "fail")
            over = any(r.get("oversubscribed") for _, r in timed)
            title = (f"Ranking at {t} thread{'s' if t != 1 else ''} ({preset})" + (f" on {host}" if multi_host else "")
                     + (" — OVERSUBSCRIBED: more threads than usable cores" if over else ""))
            out.append(Table(title, ["#", "arch", "variant", "executes", "p50 (ms)", "vs ONNX Runtime fp32",
                                     "vs PyTorch eager", "accuracy kept (drop vs fp32 [95 % CI], verdict, top-1 "
                                     "agreement)", "status"], rows, classes,
                             "Speed-ups are p50 ratios against the same architecture measured in the same run at the "
                             "same thread count (above 1 is faster). Latency is Classifier.predict, what deploys. "
                             "Only status ok is ever recommended."))
    return out


def scaling_table(variants: list[MeasuredVariant]) -> Table | None:
    """Thread scaling per variant: speed-up over its own 1-thread p50 and efficiency
    (speed-up / threads); oversubscribed counts are marked, never read as scaling."""
    rows = []
    for v in variants:
        one = v.by_threads.get(1)
        if not one or not is_measured(one):
            continue
        cells = []
        for t in sorted(v.by_threads):
            r = v.by_threads[t]
            if t == 1 or not is_measured(r):
                continue
            sp = one["p50_ms"] / r["p50_ms"]
            cells.append(f"{t}t: {sp:.2f}x ({100 * sp / t:.0f} %)" + (" oversubscribed" if r.get("oversubscribed") else ""))
        if cells:
            rows.append([v.host, v.arch, v.label, fmt_ms(one["p50_ms"]), "; ".join(cells)])
    if not rows:
        return None
    return Table("Thread scaling", ["host", "arch", "variant", "p50 at 1 thread (ms)",
                                    "speed-up over 1 thread (efficiency = speed-up / threads)"], rows,
                 note="Efficiency below 100 % is lost to synchronisation, memory bandwidth or too little work per "
                      "thread; counts above the usable cores are oversubscribed and say nothing about scaling.")


def published_table(manifests: dict[str, dict], archs: list[str]) -> Table:
    """The paper's figures beside the params/GFLOPs of the exported preset."""
    P = PUBLISHED
    rows = []
    for arch in archs:
        pm = P["params_m"].get(arch)
        gf = P["gflops"].get(arch)
        gf_s = f"{gf[0]}-{gf[1]}" if isinstance(gf, tuple) else (f"{gf}" if gf is not None else "—")
        lat = P.get("latency_ms", {}).get(arch, {})
        thr = P.get("throughput_ips", {}).get(arch, {})
        acc = P.get("accuracy_pct", {}).get(arch)
        f1 = P.get("f1", {}).get(arch)
        here = [m for m in manifests.values() if m["arch"] == arch]
        here_s = ", ".join(f"{m['preset']}: {m.get('params', 0) / 1e6:.3f}M, {m.get('gflops', 0):.4f} GF"
                           for m in here if isinstance(m.get("params"), (int, float))) or "—"
        rows.append([arch, f"{pm}M" if pm is not None else ("~2x single stream" if arch == "concat-fusion" else "—"),
                     gf_s, fmt_num(lat.get("1"), 2) if lat else "—", fmt_num(lat.get("16"), 2) if lat else "—",
                     fmt_num(thr.get("16"), 2) if thr else "—",
                     f"{acc[0]:.2f} ± {acc[1]:.2f} %" if acc else "—",
                     f"{f1[0]:.3f} ± {f1[1]:.2f}" if f1 else "—", here_s])
    cols = ["arch", "params", "GFLOPs", "latency 1 core (ms)", "latency 16 threads (ms)",
            "throughput 16t (img/s)", "accuracy (Table I)", "F1 (Table I)", "exported here (measured, fvcore)"]
    return Table(f"Paper figures ({PUBLISHED_LABEL})", cols, rows, ["published"] * len(rows),
                 f"All columns but the last are {PUBLISHED_LABEL}: the paper-sized model on the paper's "
                 "hardware and data. The last column is the preset exported for this report.")


def host_table(hosts: dict[str, dict]) -> Table:
    from ..hostinfo import host_class_of
    rows = []
    for key, h in hosts.items():
        isa = h.get("isa") or {}
        flags = ", ".join(k for k, on in isa.items() if on) or "none reported"
        missing = ", ".join(k for k, on in isa.items() if not on)
        versions = h.get("versions") or {}
        vers = ", ".join(f"{k} {v}" for k, v in versions.items())
        cores = f"{h.get('cores_physical', '?')} physical / {h.get('cores_logical', '?')} logical"
        if h.get("cores_usable") is not None:
            cores += f" ({h['cores_usable']} usable)"
        load = f"{_load(h.get('loadavg_before'))} → {_load(h.get('loadavg_after'))}"
        peaks = h.get("gemm_peaks") or {}
        gemm_s = "; ".join(f"{t}t " + ", ".join(f"{p} {fmt_num(pk.get('gflops_per_s'), 0)}" for p, pk in pp.items())
                           for t, pp in peaks.items())
        if not gemm_s:
            gemm_s = ", ".join(f"{t}t fp32 {fmt_num(g)}" for t, g in (h.get("gemm_gflops") or {}).items()) or "—"
        rows.append([key, str(h.get("cpu_model", "?")), host_class_of(h), cores,
                     flags + (f" (absent: {missing})" if missing else ""), vers or "—", load, gemm_s])
    return Table("Hosts", ["host", "CPU", "host class", "cores", "ISA flags", "library versions",
                           "load avg before → after", "GEMM peaks (GFLOP/s, best kernel per precision)"], rows)


def _load(x) -> str:
    if isinstance(x, (list, tuple)) and x:
        return "/".join(f"{float(v):.2f}" for v in x[:3])
    return fmt_num(x, 2) if isinstance(x, (int, float)) else "?"


def flagged_records(merged: dict) -> list[dict]:
    return [r for r in merged["results"] if r.get("noisy") or r.get("oversubscribed")]
