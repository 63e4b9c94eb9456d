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
    comps = doc["comparisons"]
    groups = list(dict.fromkeys(g["group"] for c in comps for g in c["groups"]))
    fig = new_figure(figsize=(max(6.0, 1.6 * len(comps) + 3), 4.5))
    ax = fig.add_subplot(1, 1, 1)
    cmap = __import__("matplotlib").colormaps["tab20"]
    labels, x = [], 0
    for c in comps:
        by = {g["group"]: g for g in c["groups"]}
        for prec, key in (("fp32", "fp32_ms"), ("int8", "int8_ms")):
            bottom = 0.0
            for k, name in enumerate(groups):
                ms = by.get(name, {}).get(key) or 0.0
                ax.bar(x, ms, bottom=bottom, color=cmap(k % 20), label=name if x == 0 else None, width=0.7)
                bottom += ms
            off = "\n(off-target)" if c.get("latency_note") else ""
            labels.append(f"{c['arch']}\n{c['runtime']}\n{prec} @{c['threads']}T{off}")
            x += 1
        x += 0.5
    ticks = []
    pos = 0.0
    for _ in comps:
        ticks += [pos, pos + 1]
        pos += 2.5
    ax.set_xticks(ticks, labels, fontsize=7)
    ax.set_ylabel("ms per image (per-node sum, profiled)")
    ax.set_title("Layer-group time, fp32 against int8")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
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
