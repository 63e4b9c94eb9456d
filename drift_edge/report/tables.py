"""Variants (one per host, preset, arch, runtime, precision) and the report's tables.

A :class:`Table` is plain data (title, columns, rows of strings, per-row CSS class, note), rendered
the same way to markdown and HTML, so the two reports never disagree.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..models import PUBLISHED, list_models
from .merge import STATUS_LABEL, find_artifact, variant_key, variant_label

PUBLISHED_LABEL = f"published, {PUBLISHED.get('cpu', 'Intel i7-10700')}, not measured here"


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]
    row_classes: list[str] = field(default_factory=list)
    note: str | None = None


@dataclass
class Variant:
    host: str
    preset: str
    arch: str
    runtime: str
    precision: str
    status: str = "ok"
    error: str | None = None
    bytes: int | None = None
    int8_mac_share: float | None = None
    accuracy: float | None = None
    accuracy_delta: float | None = None
    top1_agreement: float | None = None
    weights: str = "unknown"
    reference: bool = False
    by_threads: dict[int, dict] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return variant_label(self.runtime, self.precision)

    @property
    def sort_key(self) -> tuple:
        names = list_models()
        a = names.index(self.arch) if self.arch in names else len(names)
        return (self.host, self.preset, a, self.arch) + variant_key(self.runtime, self.precision)

    def best(self) -> tuple[int, dict] | None:
        """(threads, record) with the lowest p50 among successful measurements at thread counts
        the host really has (an oversubscribed count is never the best)."""
        ok = [(t, r) for t, r in self.by_threads.items() if _measured(r) and not r.get("oversubscribed")]
        return min(ok, key=lambda tr: (tr[1]["p50_ms"], tr[0])) if ok else None


def _measured(r: dict) -> bool:
    return r.get("status", "ok") == "ok" and isinstance(r.get("p50_ms"), (int, float))


def _timed(r: dict) -> bool:
    """A latency was measured (the variant may still have failed its accuracy tolerance: its
    latency is shown, so a user can weigh the speed against the loss)."""
    return r.get("status") != "failed-bench" and isinstance(r.get("p50_ms"), (int, float))


def _reference_accuracy(manifest: dict | None) -> float | None:
    if not manifest:
        return None
    for k in ("eval", "reference"):
        ref = manifest.get(k)
        if isinstance(ref, dict) and isinstance(ref.get("accuracy"), (int, float)):
            return float(ref["accuracy"])
    for a in manifest.get("artifacts", []):
        if isinstance(a.get("accuracy"), (int, float)) and isinstance(a.get("accuracy_delta"), (int, float)):
            return float(a["accuracy"]) - float(a["accuracy_delta"])
    return None


def collect_variants(merged: dict, manifests: dict[str, dict]) -> list[Variant]:
    """Join bench results with manifest artifacts into one :class:`Variant` per host and
    (preset, arch, runtime, precision); manifest artifacts that were never benchmarked still
    appear (their latency cells stay empty), so a failed export is visible."""
    variants: dict[tuple, Variant] = {}
    hosts = list(merged["hosts"]) or ["unknown-host"]
    for r in merged["results"]:
        preset = r.get("preset") or _guess_preset(manifests, r["arch"])
        key = (r["host"], preset, r["arch"], r["runtime"], r["precision"])
        v = variants.get(key)
        if v is None:
            v = variants[key] = Variant(host=r["host"], preset=preset, arch=r["arch"], runtime=r["runtime"],
                                        precision=r["precision"])
            _fill_from_manifest(v, manifests.get(f"{preset}/{r['arch']}"), r.get("artifact"))
        v.by_threads[int(r["threads"])] = r
        if r.get("weights"):
            if v.weights in ("unknown", "trained") or r["weights"] == "random-init":
                v.weights = r["weights"]
        for k in ("int8_mac_share", "accuracy", "accuracy_delta", "top1_agreement"):
            if getattr(v, k) is None and isinstance(r.get(k), (int, float)):
                setattr(v, k, float(r[k]))
        if v.bytes is None and isinstance(r.get("file_bytes"), int):
            v.bytes = r["file_bytes"]
        if r.get("status", "ok") != "ok" and v.status == "ok":
            v.status = r["status"]
            v.error = r.get("error")
    for mkey, m in manifests.items():
        for a in m.get("artifacts", []):
            for h in hosts:
                key = (h, m["preset"], m["arch"], a.get("runtime"), a.get("precision"))
                if key not in variants:
                    v = variants[key] = Variant(host=h, preset=m["preset"], arch=m["arch"],
                                                runtime=a.get("runtime", "?"), precision=a.get("precision", "?"))
                    _fill_from_manifest(v, m, a.get("path"))
    for v in variants.values():
        if v.int8_mac_share is None and v.precision == "fp32":
            v.int8_mac_share = 0.0
        if v.weights == "random-init":  # an untrained model's accuracy means nothing: never show one
            v.accuracy = v.accuracy_delta = None
    return sorted(variants.values(), key=lambda v: v.sort_key)


def _guess_preset(manifests: dict, arch: str) -> str:
    presets = sorted({m["preset"] for m in manifests.values() if m["arch"] == arch})
    return presets[0] if len(presets) == 1 else "?"


def _fill_from_manifest(v: Variant, manifest: dict | None, artifact_path) -> None:
    if manifest:
        v.weights = str(manifest.get("weights", v.weights))
    if v.runtime == "torch" and v.precision == "fp32":
        v.reference = True
        v.accuracy = _reference_accuracy(manifest)
        v.accuracy_delta = 0.0
        v.top1_agreement = 1.0
        v.int8_mac_share = 0.0
        return
    a = find_artifact(manifest, v.runtime, v.precision, artifact_path)
    if a is None:
        return
    v.status = a.get("status", v.status)
    v.error = a.get("error")
    v.bytes = a.get("bytes", v.bytes)
    for k in ("int8_mac_share", "accuracy", "accuracy_delta", "top1_agreement"):
        if isinstance(a.get(k), (int, float)):
            setattr(v, k, float(a[k]))
    if v.int8_mac_share is None and v.precision == "fp32":
        v.int8_mac_share = 0.0


# ---------------------------------------------------------------- formatting helpers
def fmt_ms(x) -> str:
    if not isinstance(x, (int, float)):
        return "—"
    return f"{x:.3f}" if x < 1 else f"{x:.2f}" if x < 100 else f"{x:.1f}"


def fmt_pct(x, digits: int = 1) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{100 * x:.{digits}f} %"


def fmt_share(x) -> str:
    if not isinstance(x, (int, float)):
        return "—"
    if 0 < x < 0.01:
        return f"{100 * x:.2f} %"
    return f"{100 * x:.0f} %"


def fmt_pts(x) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{100 * x:+.2f} pts"


def fmt_bytes(n) -> str:
    if not isinstance(n, (int, float)):
        return "—"
    for unit, div in (("MB", 1e6), ("kB", 1e3)):
        if n >= div:
            return f"{n / div:.2f} {unit}"
    return f"{int(n)} B"


def fmt_num(x, digits: int = 1) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{x:.{digits}f}"


def status_label(s: str) -> str:
    return STATUS_LABEL.get(s, s)


def thread_counts(variants: list[Variant], host: str | None = None) -> list[int]:
    return sorted({t for v in variants if host is None or v.host == host for t in v.by_threads})


# ---------------------------------------------------------------- tables
def arch_tables(variants: list[Variant]) -> list[Table]:
    """Per host and architecture: the runtime x precision matrix with status, size, int8 MAC
    share, accuracy, delta, top-1 agreement, p50 and p90 at each thread count, throughput and
    peak RSS (at the fastest thread count)."""
    tables = []
    groups: dict[tuple, list[Variant]] = {}
    for v in variants:
        groups.setdefault((v.host, v.preset, v.arch), []).append(v)
    multi_host = len({v.host for v in variants}) > 1
    for (host, preset, arch), vs in groups.items():
        threads = thread_counts(vs)
        cols = ["runtime", "precision", "status", "size", "int8 MACs", "accuracy", "Δ accuracy", "top-1 agr."]
        cols += [f"{t} thread{'s' if t != 1 else ''}: p50 / p90 (ms)" for t in threads]
        cols += ["throughput (img/s)", "peak RSS (MB)"]
        rows, classes = [], []
        for v in vs:
            status = status_label(v.status)
            if v.error:
                status += f" ({str(v.error).splitlines()[0][:80]})"
            rnd = v.weights == "random-init"
            row = [variant_label(v.runtime, "").strip(), v.precision, status, fmt_bytes(v.bytes),
                   fmt_share(v.int8_mac_share), "n/a (random)" if rnd else fmt_pct(v.accuracy),
                   "reference" if v.reference else "n/a" if rnd else fmt_pts(v.accuracy_delta),
                   "reference" if v.reference else fmt_pct(v.top1_agreement)]
            noisy = False
            for t in threads:
                r = v.by_threads.get(t)
                if r is None or not _timed(r):
                    row.append("—" if r is None else str(r.get("status", "failed")))
                    continue
                flag = " ~" if (r.get("noisy") or r.get("oversubscribed")) else ""
                noisy = noisy or bool(flag)
                row.append(f"{fmt_ms(r['p50_ms'])} / {fmt_ms(r.get('p90_ms'))}{flag}")
            b = v.best()
            if b:
                t, r = b
                row += [f"{fmt_num(r.get('throughput_ips'))} @{t}t", fmt_num(r.get("peak_rss_mb"))]
            else:
                row += ["—", "—"]
            rows.append(row)
            classes.append("ok" if v.status == "ok" else "fail")
            if noisy and classes[-1] == "ok":
                classes[-1] = "noisy"
        title = f"{arch} ({preset})" + (f" on {host}" if multi_host else "")
        note = ("Δ accuracy and top-1 agreement are against the fp32 PyTorch model on the same held-out "
                "samples. '~' marks a noisy or oversubscribed measurement. Throughput and peak RSS are at "
                "the fastest thread count.")
        tables.append(Table(title, cols, rows, classes, note))
    return tables


def ranking_tables(variants: list[Variant]) -> list[Table]:
    """Per host, preset and thread count: every (arch, runtime, precision) ranked by p50, with its
    speed-up over ONNX Runtime fp32 and over PyTorch eager fp32 of the same arch (same run, same
    threads) and the accuracy it keeps. The speed-ups are ratios of medians measured in one run."""
    out = []
    groups: dict[tuple, list[Variant]] = {}
    for v in variants:
        groups.setdefault((v.host, v.preset), []).append(v)
    multi_host = len({v.host for v in variants}) > 1
    for (host, preset), vs in groups.items():
        for t in thread_counts(vs):
            rows, classes = [], []
            ref = {}
            for v in vs:
                r = v.by_threads.get(t)
                if r is not None and _measured(r) and (v.runtime, v.precision) in (("onnxruntime", "fp32"),
                                                                                    ("torch", "fp32")):
                    ref[(v.arch, v.runtime)] = r["p50_ms"]
            timed = [(v, v.by_threads[t]) for v in vs if t in v.by_threads and _timed(v.by_threads[t])]
            timed.sort(key=lambda vr: vr[1]["p50_ms"])
            for rank, (v, r) in enumerate(timed, 1):
                ort, eager = ref.get((v.arch, "onnxruntime")), ref.get((v.arch, "torch"))
                rnd = v.weights == "random-init"
                keeps = ("reference" if v.reference else "n/a (random)" if rnd
                         else f"{fmt_pts(v.accuracy_delta)}, agr. {fmt_pct(v.top1_agreement)}")
                rows.append([str(rank), v.arch, v.label, f"{fmt_ms(r['p50_ms'])}{' ~' if r.get('noisy') else ''}",
                             fmt_x(ort / r["p50_ms"]) if ort else "—", fmt_x(eager / r["p50_ms"]) if eager else "—",
                             keeps, status_label(v.status)])
                classes.append("ok" if v.status == "ok" else "fail")
            over = any(r.get("oversubscribed") for _, r in timed)
            title = (f"Ranking at {t} thread{'s' if t != 1 else ''} ({preset})" + (f" on {host}" if multi_host else "")
                     + (" — OVERSUBSCRIBED: more threads than usable cores" if over else ""))
            out.append(Table(title, ["#", "arch", "variant", "p50 (ms)", "vs ONNX Runtime fp32", "vs PyTorch eager",
                                     "accuracy kept (Δ vs fp32, top-1 agreement)", "status"], rows, classes,
                             "Speed-ups are p50 ratios against the same architecture measured in the same run at the "
                             "same thread count (above 1 is faster). Latency is Classifier.predict, what deploys."))
    return out


def scaling_table(variants: list[Variant]) -> Table | None:
    """Thread scaling per variant: speed-up over its own 1-thread p50 and efficiency
    (speed-up / threads); oversubscribed counts are marked, never read as scaling."""
    rows = []
    for v in variants:
        one = v.by_threads.get(1)
        if not one or not _measured(one):
            continue
        cells = []
        for t in sorted(v.by_threads):
            r = v.by_threads[t]
            if t == 1 or not _measured(r):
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


def fmt_x(x) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{x:.2f}x"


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
        rows.append([key, str(h.get("cpu_model", "?")), cores, flags + (f" (absent: {missing})" if missing else ""),
                     vers or "—", load, gemm_s])
    return Table("Hosts", ["host", "CPU", "cores", "ISA flags", "library versions", "load avg before → after",
                           "GEMM peaks (GFLOP/s, best kernel per precision)"], rows)


def _load(x) -> str:
    if isinstance(x, (list, tuple)) and x:
        return "/".join(f"{float(v):.2f}" for v in x[:3])
    return fmt_num(x, 2) if isinstance(x, (int, float)) else "?"


def flagged_records(merged: dict) -> list[dict]:
    return [r for r in merged["results"] if r.get("noisy") or r.get("oversubscribed")]
