"""The single band-ratio study (paper Table II): one ratio-only model per ordered band pair,
beside the published accuracies."""
from __future__ import annotations

import time
from datetime import datetime, timezone

from .. import mdtable
from ..bands import all_ordered_pairs, pair_names
from ..train import TrainData, prepare, recipe_for, train_model
from .common import SCHEMA_VERSION, TrainFn, _log, _majority_note, _test_metrics, _weights

TABLE2_LABEL = "published (paper Table II), real oil-on-soil data, RedEdge-P"

# Table II of the paper, in its printed order (row by row, three cells per row): single
# band-ratio accuracy (%), real oil-on-soil data, RedEdge-P band numbers (1-based).
# The paper lists 27 of the 30 ordered pairs; B5/B2, B5/B3 and B6/B1 are not in it.
TABLE2_PUBLISHED: list[tuple[str, float]] = [
    ("B1/B2", 98.4), ("B2/B1", 92.7), ("B1/B3", 98.5),
    ("B2/B3", 85.0), ("B3/B2", 99.7), ("B1/B4", 98.5),
    ("B3/B4", 98.4), ("B4/B3", 91.3), ("B1/B5", 98.5),
    ("B4/B5", 98.4), ("B5/B4", 98.5), ("B1/B6", 97.5),
    ("B5/B6", 96.8), ("B6/B5", 98.5), ("B2/B4", 98.5),
    ("B2/B5", 98.5), ("B2/B6", 98.5), ("B3/B1", 95.6),
    ("B3/B5", 95.6), ("B3/B6", 98.5), ("B4/B1", 91.3),
    ("B4/B2", 94.2), ("B4/B6", 98.5), ("B5/B1", 92.7),
    ("B6/B2", 99.9), ("B6/B3", 94.2), ("B6/B4", 98.5),
]
# Small default epoch counts per preset for the 30-model ratio study (None: the recipe's default).
RATIO_DEFAULT_EPOCHS = {"tiny": 6}


def _parse_name(name: str) -> tuple[int, int]:
    p, q = name.split("/")
    return int(p[1:]) - 1, int(q[1:]) - 1


def table2_pair_order(n_bands: int) -> list[tuple[int, int]]:
    """All ``B(B-1)`` ordered pairs (0-based): the paper's Table II order for the pairs it lists
    (six bands), then the remaining pairs in lexicographic order."""
    pairs = all_ordered_pairs(n_bands)
    listed = [_parse_name(n) for n, _ in TABLE2_PUBLISHED] if n_bands == 6 else []
    return listed + [pq for pq in pairs if pq not in listed]


def ratio_experiment(preset: str = "tiny", *, data: str = "synthetic", seed: int = 42,
                     epochs: int | None = None, n_samples: int | None = None,
                     pairs: list[tuple[int, int]] | None = None, progress: bool = True,
                     train_fn: TrainFn | None = None) -> dict:
    """Train one ratio-only classifier per ordered pair (``ratio_pairs=[(p, q)]``) with the
    baseline recipe and report its test accuracy; by default all ``B(B-1)`` pairs."""
    from ..bands import get_sensor
    from ..models import get_preset, make_config

    train_fn = train_fn or train_model
    sensor = get_sensor(get_preset(preset)["sensor"])
    order = table2_pair_order(sensor.n_bands)
    pairs = order if pairs is None else [tuple(p) for p in pairs]
    if epochs is None:
        epochs = RATIO_DEFAULT_EPOCHS.get(preset)
    recipe = recipe_for("ratio-only", preset, epochs=epochs)
    spec = TrainData(data, n_samples)
    published = dict(TABLE2_PUBLISHED) if sensor.name == "rededge-p" else {}
    rows = []
    t0 = time.perf_counter()
    for i, (p, q) in enumerate(pairs, 1):
        name = pair_names([(p, q)])[0]
        overrides = {"ratio_pairs": [(p, q)]}
        # normalisation statistics depend on the ratio pair, so the dataset is prepared per pair
        prepared = (prepare(spec, make_config("ratio-only", preset, **overrides))
                    if train_fn is train_model else None)
        model, meta = train_fn("ratio-only", preset, recipe=recipe, data=spec, prepared=prepared, seed=seed,
                               model_overrides=overrides, out=None, progress=False)
        m = _test_metrics(meta)
        ti = (meta or {}).get("train_info") or {}
        rows.append({"pair": [p, q], "name": name,
                     "band_names": pair_names([(p, q)], sensor)[0],
                     "accuracy": m["accuracy"], "f1": m["f1"], "n_test": m["n_test"],
                     "majority_class_accuracy": m["majority"], "epochs_run": ti.get("epochs_run"),
                     "weights": _weights(meta), "published_accuracy_pct": published.get(name)})
        _log(progress, f"[{i}/{len(pairs)}] ratio {name} ({rows[-1]['band_names']}): "
                       f"test accuracy {100 * m['accuracy']:.1f} %  ({time.perf_counter() - t0:.0f} s)")
    return {"schema_version": SCHEMA_VERSION, "experiment": "single-band-ratio (paper Table II)",
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "preset": preset, "data": data, "sensor": sensor.name, "band_names": list(sensor.band_names),
            "seed": seed, "epochs": epochs, "n_samples": n_samples, "arch": "ratio-only",
            "results": rows,
            "published": {"label": TABLE2_LABEL,
                          "accuracy_pct": dict(TABLE2_PUBLISHED),
                          "not_listed": [n for n in pair_names(all_ordered_pairs(6))
                                         if n not in dict(TABLE2_PUBLISHED)]}}


def _grid(cells: list[tuple[str, str]], ncols: int = 3) -> list[str]:
    """Table II's layout: ``ncols`` (pair, accuracy) cells per row, row by row."""
    rows = []
    for i in range(0, len(cells), ncols):
        chunk = cells[i:i + ncols] + [("", "")] * (ncols - len(cells[i:i + ncols]))
        rows.append([v for cell in chunk for v in cell])
    return mdtable.markdown(["pair", "acc (%)"] * ncols, rows, align="lr" * ncols).splitlines()


def _pct(p: float | None) -> str:
    return "-" if p is None else f"{p:.1f}"


def ratio_markdown(report: dict) -> str:
    """Table II layout: a 3-column grid of ``B1/B2 | acc`` cells (1-based band numbers) in the
    paper's order, ours beside the published grid, then a per-pair comparison table."""
    rows = report["results"]
    bands = ", ".join(f"B{i + 1} {b}" for i, b in enumerate(report["band_names"]))
    ep = report["epochs"] if report["epochs"] is not None else "recipe default"
    weights = sorted({r["weights"] for r in rows})
    lines = ["## Single band-ratio classification accuracy (paper Table II layout)", "",
             f"Measured here: ratio-only, one ratio per model, preset `{report['preset']}`, data "
             f"`{report['data']}`, seed {report['seed']}, epochs {ep}, weights {'/'.join(weights)}; "
             f"bands {bands}.", ""]
    if report["data"] == "synthetic":
        lines += ["*Synthetic scenes: these accuracies say how the toolkit behaves, not how oil on soil "
                  "looks; the published column is real data.*", ""]
    lines += _majority_note(rows)
    lines += ["### Measured here", ""]
    lines += _grid([(r["name"], f"{100 * r['accuracy']:.1f}") for r in rows])
    pub = report["published"]["accuracy_pct"]
    if report["sensor"] == "rededge-p":
        lines += ["", f"### {report['published']['label']}", ""]
        lines += _grid([(n, f"{a:.1f}") for n, a in TABLE2_PUBLISHED])
        lines += ["", "Not listed in the paper: " + ", ".join(report["published"]["not_listed"]) + ".", ""]
        lines += ["### Per pair", "", mdtable.markdown(
            ["pair", "bands", "measured acc (%)", "F1", "published acc (%)"],
            [[r["name"], r["band_names"], f"{100 * r['accuracy']:.1f}", f"{r['f1']:.3f}", _pct(pub.get(r["name"]))]
             for r in rows], align="llrrr")]
    lines.append("")
    return "\n".join(lines)
