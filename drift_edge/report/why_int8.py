"""The report's section "Why int8 buys N x here", from a ``drift-edge profile`` document: per
host, architecture, runtime and thread count, the layer groups that hold most of the int8 time,
the layers still in float and what they cost, how far the int8 convolutions are from the best int8
rate the host reached, and a stacked bar of layer-group time, fp32 against int8, per runtime."""
from __future__ import annotations

from pathlib import Path

from ..console import host_label
from ..figures import new_figure, png_bytes
from ..profile.tables import GROUP_COLUMNS, across_columns, across_lines, across_rows, group_rows, why_lines
from .document import Image, Section, Table
from .studies import load_study

PLOT = "profile-layer-groups.png"


def load_profile_results(path, presets: list[str]) -> dict | None:
    """The profile JSON at ``path`` when it is for one of ``presets``; None when ``path`` does not
    exist (the default is optional); BadInput when it is not a valid profile document."""
    from ..profile.schema import validate_profile
    doc = load_study(path, "profile results", validate_profile, "drift-edge profile")
    return doc if doc is not None and doc["settings"]["preset"] in presets else None


def _headline(doc: dict) -> str:
    xs = [c["speedup"] for c in doc["comparisons"] if c.get("speedup")]
    if not xs:
        return "Why int8 buys what it buys here"
    lo, hi = min(xs), max(xs)
    return f"Why int8 buys {lo:.2f}x" + (f"-{hi:.2f}x" if hi - lo >= 0.01 else "") + " here"


def plot_layer_groups(doc: dict, path: Path) -> Path:
    """Stacked bars: per comparison an fp32 and an int8 bar, each segment one layer group's ms."""
    import numpy as np
    comps = doc["comparisons"]
    groups = list(dict.fromkeys(g["group"] for c in comps for g in c["groups"]))
    row = {name: k for k, name in enumerate(groups)}
    # ms[k, j]: layer group k in bar j (two bars per comparison, fp32 then int8), drawn as one
    # collection per group of the segments it has: the time goes with the document's group rows
    # (bounded by drift_edge.profile.schema), not with one artist per group and bar
    ms = np.zeros((len(groups), 2 * len(comps)))
    labels = []
    for i, c in enumerate(comps):
        for g in c["groups"]:
            ms[row[g["group"]], 2 * i: 2 * i + 2] += (g["fp32_ms"], g["int8_ms"])
        off = "\n(off-target)" if c.get("latency_note") else ""
        labels += [f"{c['arch']}\n{c['runtime']}\n{prec} @{c['threads']}T{off}" for prec in ("fp32", "int8")]
    bottom = np.cumsum(ms, axis=0) - ms
    x = np.arange(2 * len(comps)) + 0.5 * (np.arange(2 * len(comps)) // 2)   # a gap between comparisons
    fig = new_figure(figsize=(max(6.0, 1.6 * len(comps) + 3), 4.5))
    ax = fig.add_subplot(1, 1, 1)
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch
    cmap, handles = colormaps["tab20"], []
    for k, name in enumerate(groups):
        has = ms[k] > 0
        x0, x1, y0 = x[has] - 0.35, x[has] + 0.35, bottom[k][has]
        y1 = y0 + ms[k][has]
        corners = np.stack([np.stack(c, axis=1) for c in ((x0, y0), (x0, y1), (x1, y1), (x1, y0))], axis=1)
        ax.add_collection(PolyCollection(corners, facecolors=[cmap(k % 20)], edgecolors="none"))
        handles.append(Patch(color=cmap(k % 20), label=name))
    ax.autoscale_view()
    ax.set_ylim(bottom=0)
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("ms per image (per-node sum, profiled)")
    ax.set_title("Layer-group time, fp32 against int8")
    ax.legend(handles=handles, fontsize=7, ncol=max(2, -(-len(groups) // 16)), loc="upper right")
    path.write_bytes(png_bytes(fig))
    return path


def why_int8_section(doc: dict, source: str, out_dir: Path) -> Section:
    host = doc.get("host") or {}
    sec = Section(_headline(doc), anchor="why-int8")
    weights = {p.get("weights") for p in doc["profiles"]}
    sec.paragraphs.append(
        f"From {source}: `drift-edge profile` on {host_label(host)}, "
        f"{doc['settings'].get('runs')} profiled runs per variant, through the deploy session in a fresh process "
        "(a separate run from the bench: profiling adds overhead, stated per variant). Times are medians per node "
        "and run, summed per layer group; '% int8 peak' is against the best int8 rate this host reached in that run.")
    if "random-init" in weights:
        sec.paragraphs.append("RANDOM-INIT weights in some profiles: the times are real, the SQNR has no accuracy "
                              "meaning.")
    for c in doc["comparisons"]:
        sec.tables.append(Table(f"{c['arch']}, {c['runtime']}: fp32 vs {c['int8_precision']} at {c['threads']} "
                                "thread(s)", GROUP_COLUMNS, [[("-" if v is None else str(v)) for v in r]
                                                             for r in group_rows(c)],
                                note=" ".join(why_lines(c))))
    for a in doc.get("across") or []:
        sec.tables.append(Table(f"{a['arch']}, {a['precision']} at {a['threads']} thread(s): runtime by runtime",
                                across_columns(a), [[("-" if v is None else str(v)) for v in r] for r in across_rows(a)],
                                note=" ".join(across_lines(a))))
    if doc["comparisons"]:
        plot_layer_groups(doc, out_dir / PLOT)
        sec.images.append(Image(PLOT, "Layer-group time per image, fp32 against int8, per runtime (profiled)"))
    for key, s in (doc.get("sqnr") or {}).items():
        if isinstance(s, dict) and s.get("error"):
            sec.bullets.append(f"SQNR of {key}: {s['error']}")
    for s in doc.get("skipped", []):
        sec.bullets.append(f"not profiled: {s['arch']} {s['runtime']}:{s['precision']} ({s['reason']})")
    return sec
