"""PNG plots of a report. Figures are built with ``matplotlib.figure.Figure`` and rendered to PNG
bytes, without pyplot: the caller's matplotlib backend is never changed and nothing is shown.

Thread counts above the host's usable cores (``oversubscribed`` records) are drawn apart: hollow
markers on a dotted segment, never joined to the measured curve as if they were comparable.
"""
from __future__ import annotations

from pathlib import Path

from .. import catalog
from ..figures import new_figure, png_bytes
from .merge import PRECISION_ORDER, variant_key
from .variants import MeasuredVariant, p50_of, thread_counts

_LINESTYLES = ["-", "--", ":", "-."]
_ARCH_COLORS = {"raw-only": "#1b9e77", "ratio-only": "#d95f02", "concat-fusion": "#7570b3", "drift": "#e7298a"}


def _color(v: MeasuredVariant) -> str:
    return catalog.color(v.runtime, v.precision)


def _save(fig, path: Path) -> Path:
    path.write_bytes(png_bytes(fig))
    return path


def _grid(n: int):
    cols = min(2, max(n, 1))
    rows = (max(n, 1) + cols - 1) // cols
    fig = new_figure(figsize=(6.2 * cols, 3.9 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat


def _archs(variants):
    seen = []
    for v in variants:
        if v.arch not in seen:
            seen.append(v.arch)
    return seen


def plot_latency_threads(variants: list[MeasuredVariant], path: Path) -> Path:
    """p50 latency against threads, one panel per architecture, one line per variant (and host);
    whiskers reach the p90."""
    archs = _archs(variants)
    hosts = sorted({v.host for v in variants})
    fig, axes = _grid(len(archs))
    for ax, arch in zip(axes, archs):
        for v in (v for v in variants if v.arch == arch):
            pts = sorted((t, r) for t, r in v.by_threads.items()
                         if r.get("status", "ok") == "ok" and isinstance(r.get("p50_ms"), (int, float)))
            if not pts:
                continue
            ls = _LINESTYLES[hosts.index(v.host) % len(_LINESTYLES)]
            label = v.label + (f" [{v.host}]" if len(hosts) > 1 else "")
            fair = [(t, r) for t, r in pts if not r.get("oversubscribed")]
            over = [(t, r) for t, r in pts if r.get("oversubscribed")]
            for i, (group, style) in enumerate(((fair, ls), (over, ":"))):
                if not group:
                    continue
                if group is over and fair:   # a dotted bridge from the last fair point, hollow markers
                    group = [fair[-1]] + group
                ts = [t for t, _ in group]
                p50 = [r["p50_ms"] for _, r in group]
                up = [max(0.0, (r.get("p90_ms") or r["p50_ms"]) - r["p50_ms"]) for _, r in group]
                ax.errorbar(ts, p50, yerr=[[0.0] * len(up), up], marker=catalog.marker(v.runtime), linestyle=style,
                            color=_color(v), capsize=4, label=label if i == 0 or not fair else None,
                            mfc="none" if i == 1 else _color(v))
        ax.set_title(arch)
        ax.set_xlabel("threads")
        ax.set_yscale("log")
        ax.set_ylabel("p50 latency (ms, log), whisker to p90")
        ts_all = thread_counts([v for v in variants if v.arch == arch])
        if ts_all:
            ax.set_xticks(ts_all)
        ax.grid(alpha=0.3)
        if ax.lines or ax.collections:
            ax.legend(fontsize=7)
    fig.suptitle("Latency against threads (batch 1); hollow markers on dotted lines: more threads than usable cores")
    return _save(fig, path)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points not dominated when minimising x (latency) and maximising y
    (accuracy retention), in increasing x."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best_y = [], float("-inf")
    for i in order:
        if points[i][1] > best_y:
            front.append(i)
            best_y = points[i][1]
    return front


def plot_pareto(variants: list[MeasuredVariant], path: Path, *, random_init: bool) -> Path:
    """Accuracy retention (Δ accuracy vs fp32, points; top-1 agreement with fp32 where no accuracy
    was measured, as with random-init weights) against p50 latency at each variant's fastest
    thread count, one panel per host and preset (latencies of two presets are not comparable);
    the Pareto front is drawn as a step line. A panel whose preset has random-init weights (or
    every panel, with ``random_init`` true) is titled as such. Variants that are inconclusive or
    failed their tolerance are drawn (their latency is real), hollow."""
    panels = sorted({(v.host, v.preset) for v in variants})
    scale = 100.0
    fig, axes = _grid(len(panels))
    for ax, (host, preset) in zip(axes, panels):
        mine = [v for v in variants if v.host == host and v.preset == preset]
        rnd = random_init is True or any(v.weights == "random-init" for v in mine)
        use_delta = not rnd and any(v.accuracy_delta is not None and not v.reference for v in mine)
        attr = "accuracy_delta" if use_delta else "top1_agreement"
        pts, labels, cols, marks, hollow = [], [], [], [], []
        for v in mine:
            if v.status not in ("ok", "failed-tolerance", "inconclusive") or getattr(v, attr) is None:
                continue
            b = v.fastest_timed()
            if not b:
                continue
            t, r = b
            pts.append((r["p50_ms"], scale * getattr(v, attr)))
            labels.append(f"{v.arch} {v.runtime} {v.precision} @{t}t" + ("" if v.status == "ok" else f" ({v.status})"))
            cols.append(_ARCH_COLORS.get(v.arch, "#333333"))
            marks.append(catalog.marker(v.runtime))
            hollow.append(v.status != "ok")
        for (x, y), c, m, h in zip(pts, cols, marks, hollow):
            ax.scatter([x], [y], marker=m, s=45, zorder=3, edgecolors=c, facecolors="none" if h else c)
        front = pareto_front([p for p, h in zip(pts, hollow) if not h])
        ok_idx = [i for i, h in enumerate(hollow) if not h]
        front = [ok_idx[i] for i in front]
        if front:
            fx = [pts[i][0] for i in front]
            fy = [pts[i][1] for i in front]
            ax.step(fx, fy, where="post", color="black", linewidth=1.2, zorder=2, label="Pareto front (status ok)")
            ax.scatter(fx, fy, facecolors="none", edgecolors="black", s=140, zorder=4)
            for i in front:
                ax.annotate(labels[i], pts[i], textcoords="offset points", xytext=(6, 4), fontsize=7)
        for arch, c in _ARCH_COLORS.items():
            if c in cols:
                ax.scatter([], [], color=c, label=arch)
        for rt in catalog.ordered(catalog.runtimes()):
            m = catalog.marker(rt)
            if m in marks:
                ax.scatter([], [], color="grey", marker=m, label=rt)
        ax.set_xlabel("p50 latency (ms), fastest thread count")
        ax.set_ylabel("Δ accuracy vs fp32 (pts)" if use_delta else "top-1 agreement with fp32 (%)")
        title = f"{host}, preset {preset}"
        ax.set_title(title + (" — RANDOM-INIT weights: top-1 agreement, not accuracy" if rnd else ""),
                     fontsize=9 if rnd else 11, color="#b00020" if rnd else "black")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Accuracy retention against latency (hollow: inconclusive or failed tolerance, never recommended)")
    return _save(fig, path)


def plot_speedup(variants: list[MeasuredVariant], path: Path) -> Path:
    """Speed-up of every variant over PyTorch eager fp32 (same host, arch, thread count)."""
    hosts = sorted({v.host for v in variants})
    panels = [(h, t) for h in hosts for t in thread_counts(variants, h)]
    fig, axes = _grid(len(panels))
    for ax, (host, t) in zip(axes, panels):
        archs = _archs([v for v in variants if v.host == host])
        kinds = sorted({(v.runtime, v.precision) for v in variants if v.host == host and v.runtime != "torch"},
                       key=lambda k: variant_key(*k))
        width = 0.8 / max(len(kinds), 1)
        for k, (rt, pr) in enumerate(kinds):
            xs, ys = [], []
            for i, arch in enumerate(archs):
                base = _p50(variants, host, arch, "torch", "fp32", t)
                val = _p50(variants, host, arch, rt, pr, t)
                if base and val:
                    xs.append(i + (k - (len(kinds) - 1) / 2) * width)
                    ys.append(base / val)
            ax.bar(xs, ys, width=width, color=catalog.color(rt, pr), label=f"{rt} {pr}")
        ax.axhline(1.0, color="black", linewidth=0.8)
        if ax.patches:
            ax.set_yscale("log")
        ax.set_xticks(range(len(archs)))
        ax.set_xticklabels(archs, fontsize=8)
        ax.set_ylabel("speed-up over eager fp32 (x, log; <1 is slower)")
        ax.set_title(f"{host}, {t} thread{'s' if t != 1 else ''}" if len(hosts) > 1 else f"{t} thread{'s' if t != 1 else ''}")
        ax.grid(axis="y", alpha=0.3)
        if kinds:
            ax.legend(fontsize=7)
    fig.suptitle("Speed-up over PyTorch eager fp32 (p50, batch 1)")
    return _save(fig, path)


def _p50(variants, host, arch, runtime, precision, threads):
    for v in variants:
        p = p50_of(v.by_threads.get(threads)) if (v.host, v.arch, v.runtime, v.precision) == (
            host, arch, runtime, precision) else None
        if p is not None:
            return p
    return None


def plot_size(variants: list[MeasuredVariant], path: Path) -> Path:
    """Artifact size per architecture and variant (one host's view; sizes do not depend on it)."""
    host = sorted({v.host for v in variants})[0] if variants else None
    vs = [v for v in variants if v.host == host and isinstance(v.bytes, (int, float))]
    archs = _archs(vs)
    kinds = sorted({(v.runtime, v.precision) for v in vs}, key=lambda k: variant_key(*k))
    fig = new_figure(figsize=(10, 4.2))
    ax = fig.subplots()
    width = 0.8 / max(len(kinds), 1)
    for k, kind in enumerate(kinds):
        xs, ys = [], []
        for i, arch in enumerate(archs):
            for v in vs:
                if v.arch == arch and (v.runtime, v.precision) == kind:
                    xs.append(i + (k - (len(kinds) - 1) / 2) * width)
                    ys.append(v.bytes / 1e6)
        ax.bar(xs, ys, width=width, color=catalog.color(*kind), label=f"{kind[0]} {kind[1]}")
    ax.set_xticks(range(len(archs)))
    ax.set_xticklabels(archs)
    ax.set_ylabel("file size (MB)")
    ax.grid(axis="y", alpha=0.3)
    if kinds:
        ax.legend(fontsize=7, ncol=2)
    ax.set_title("Model size on disk")
    return _save(fig, path)


PLOTS = (
    ("latency_threads.png", "p50 latency against threads per architecture and variant; whiskers reach the p90."),
    ("pareto.png", "Accuracy retention (Δ accuracy vs fp32) against p50 latency; the Pareto front is the step line."),
    ("speedup.png", "Speed-up over PyTorch eager fp32 at the same thread count (above 1 is faster)."),
    ("size.png", "Model size on disk per architecture and variant."),
)


def make_plots(variants: list[MeasuredVariant], out_dir: Path, *, random_init: bool) -> list[tuple[str, str]]:
    out_dir = Path(out_dir)
    plot_latency_threads(variants, out_dir / "latency_threads.png")
    plot_pareto(variants, out_dir / "pareto.png", random_init=random_init)
    plot_speedup(variants, out_dir / "speedup.png")
    plot_size(variants, out_dir / "size.png")
    return list(PLOTS)


__all__ = ["make_plots", "pareto_front", "plot_latency_threads", "plot_pareto", "plot_speedup", "plot_size",
           "PRECISION_ORDER"]
