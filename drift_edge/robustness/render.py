"""The study as Markdown and as a plot (``drift-edge robustness``'s own outputs; the report's
section is drift_edge.report.studies)."""
from __future__ import annotations

import numpy as np

from .. import catalog, mdtable
from .run import PRECISION_ORDER


def random_init_warning(report: dict) -> str | None:
    if report.get("weights") == "trained":
        return None
    ri = sorted(a for a, w in report.get("weights_by_arch", {}).items() if w != "trained")
    return ("WARNING: RANDOM-INIT WEIGHTS (" + ", ".join(ri) + "): these exports were never trained, "
            "so the accuracies below are NOT meaningful; only int8-vs-fp32 agreement is. "
            "Export from trained checkpoints for real robustness figures.")


def _fmt(v, pct=True):
    if v is None:
        return "-"
    return f"{100 * v:.1f}" if pct else f"{v:.3f}"


def markdown(report: dict) -> str:
    """Per architecture: rows perturbation, columns variant (runtime precision), accuracy %;
    then the retention table of the int8 variants."""
    lines = [f"## Robustness under acquisition perturbations ({report['preset']}, data {report['data']}, "
             f"weights {report['weights']})", ""]
    warn = random_init_warning(report)
    if warn:
        lines += [f"**{warn}**", ""]
    n = report["results"][0]["n_samples"] if report["results"] else 0
    lines += [f"Accuracy (%) on {n} held-out samples; the same perturbed inputs for every variant "
              f"(seed {report['seed']}).", ""]
    by_arch: dict[str, dict] = {}
    for r in report["results"]:
        by_arch.setdefault(r["arch"], {})[(r["runtime"], r["precision"], r["perturbation"])] = r
    for arch, cells in by_arch.items():
        cols = sorted({(rt, pr) for rt, pr, _ in cells},
                      key=lambda c: (catalog.order_key(c[0]), PRECISION_ORDER.get(c[1], 9)))
        lines.append(f"### {arch}")
        lines.append("")
        rows = [[name, *(_fmt(cells[(rt, pr, name)]["accuracy"]) if (rt, pr, name) in cells else None
                         for rt, pr in cols)] for name in report["perturbations"]]
        lines += [mdtable.markdown(["perturbation", *(f"{rt} {pr}" for rt, pr in cols)], rows,
                                   align="l" + "r" * len(cols)), ""]
    if report["retention"]:
        lines += ["### Robustness retention of int8 against fp32 (same runtime)", "",
                  "accuracy ratio = int8 accuracy / fp32 accuracy under the same perturbation; "
                  "agreement = top-1 agreement with fp32 on the same perturbed inputs", ""]
        rows = [[r["arch"], r["runtime"], r["precision"], _fmt(r["mean_accuracy_ratio"], False),
                 _fmt(r["min_accuracy_ratio"], False), r["worst_perturbation"],
                 _fmt(r["mean_top1_agreement_fp32"], False), _fmt(r["min_top1_agreement_fp32"], False)]
                for r in report["retention"]]
        lines += [mdtable.markdown(["arch", "runtime", "precision", "mean acc. ratio", "min acc. ratio",
                                    "worst perturbation", "mean agreement", "min agreement"], rows,
                                   align="lllrrlrr"), ""]
    if report.get("skipped"):
        lines += ["Not evaluated: " + "; ".join(f"{s['arch']} {s['runtime']} {s['precision']} ({s['reason']})"
                                                for s in report["skipped"]), ""]
    return "\n".join(lines)


def plot_png(report: dict) -> bytes:
    """Accuracy per perturbation, one panel per architecture, one line per variant (PNG bytes)."""
    from ..figures import new_figure, png_bytes

    names = report["perturbations"]
    archs = list(dict.fromkeys(r["arch"] for r in report["results"]))
    fig = new_figure(figsize=(max(9, 0.45 * len(names) + 5), 3.0 * len(archs) + 1.8), layout=None)
    axes = fig.subplots(len(archs), 1, squeeze=False, sharex=True)
    styles = {"fp32": "-", "bf16": "-.", "int8-dynamic": "--", "int8-static": ":"}
    for ax, arch in zip(axes[:, 0], archs):
        series: dict[tuple, dict] = {}
        for r in report["results"]:
            if r["arch"] == arch:
                series.setdefault((r["runtime"], r["precision"]), {})[r["perturbation"]] = r["accuracy"]
        for (rt, pr), acc in sorted(series.items(), key=lambda kv: (catalog.order_key(kv[0][0]),
                                                                    PRECISION_ORDER.get(kv[0][1], 9))):
            ax.plot(range(len(names)), [100 * acc.get(n, np.nan) for n in names],
                    styles.get(pr, "-"), marker=catalog.marker(rt), ms=4,
                    label=f"{rt} {pr}")
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(arch, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1, 0].set_xticks(range(len(names)))
    axes[-1, 0].set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    title = f"Robustness, preset {report['preset']}, data {report['data']}"
    if report["weights"] != "trained":
        title += f"\nRANDOM-INIT WEIGHTS ({report['weights']}): accuracy NOT meaningful"
    fig.suptitle(title, fontsize=11, color="black" if report["weights"] == "trained" else "red")
    fig.tight_layout()
    return png_bytes(fig, dpi=90)
