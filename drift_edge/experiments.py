"""The paper's experiments on a dataset: the single band-ratio study (Table II) and the main
protocol (four architectures x seeds 42, 7, 21: Table I and the computational figures).

Training goes through :func:`drift_edge.train.train_model` (the paper's recipe per architecture);
the published figures sit next to ours, labelled as published (i7-10700, real oil-on-soil data),
never mixed with what was measured here.
"""
from __future__ import annotations

import statistics
import sys
import time
from datetime import datetime, timezone
from typing import Callable

import numpy as np

from .bands import all_ordered_pairs, pair_names
from .errors import BadInput

SCHEMA_VERSION = 1
PUBLISHED_LABEL = "published, i7-10700 / real data"
PAPER_SEEDS = (42, 7, 21)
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

TrainFn = Callable[..., tuple]


def _parse_name(name: str) -> tuple[int, int]:
    p, q = name.split("/")
    return int(p[1:]) - 1, int(q[1:]) - 1


def table2_pair_order(n_bands: int) -> list[tuple[int, int]]:
    """All ``B(B-1)`` ordered pairs (0-based): the paper's Table II order for the pairs it lists
    (six bands), then the remaining pairs in lexicographic order."""
    pairs = all_ordered_pairs(n_bands)
    listed = [_parse_name(n) for n, _ in TABLE2_PUBLISHED] if n_bands == 6 else []
    return listed + [pq for pq in pairs if pq not in listed]


def _default_train_fn() -> TrainFn:
    from .train import train_model
    return train_model


def _test_metrics(model, meta: dict, data: str, n_samples: int | None) -> dict:
    """Test-split accuracy and macro F1 of a training run: the run's own held-out metrics, or,
    when a training function does not report them, computed here on ``load_split(..., "test")``."""
    m = (meta or {}).get("metrics") or {}
    if "accuracy" in m and "f1" in m:
        cm = np.asarray(m.get("confusion_matrix") or [[0]])
        maj = float(cm.sum(1).max() / cm.sum()) if cm.sum() > 0 else None
        return {"accuracy": float(m["accuracy"]), "f1": float(m["f1"]), "n_test": m.get("n_test"),
                "majority": maj}
    import torch

    from .data import load_split
    from .metrics import accuracy, macro_f1
    cfg = model.config
    x, y, _ = load_split(data, cfg, "test", seed=42, n_samples=n_samples)
    model.eval()
    with torch.no_grad():
        pred = torch.cat([model(torch.from_numpy(x[i:i + 64])) for i in range(0, len(x), 64)]).argmax(1).numpy()
    return {"accuracy": accuracy(y, pred), "f1": macro_f1(y, pred, cfg.num_classes), "n_test": int(len(y)),
            "majority": float(np.bincount(y).max() / len(y))}


def _prepare(train_fn, data, arch, preset, n_samples, **overrides):
    """Load and split the dataset once for many runs, when training is drift_edge.train's."""
    from . import train as _t
    if train_fn is not _t.train_model:
        return None
    return _t.prepare(data, arch, preset, n_samples=n_samples, **overrides)


def _log(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _train(train_fn: TrainFn, arch: str, preset: str, *, data, seed, epochs, progress, n_samples,
           prepared=None, **kw):
    extra = dict(kw)
    if n_samples is not None:
        extra["n_samples"] = n_samples
    if prepared is not None:
        extra["prepared"] = prepared
    return train_fn(arch, preset, data=data, seed=seed, out=None, epochs=epochs, progress=progress, **extra)


def _weights(meta: dict) -> str:
    return (meta or {}).get("weights", "trained")


# --------------------------------------------------------------------------- Table II


def ratio_experiment(preset: str = "tiny", *, data: str = "synthetic", seed: int = 42,
                     epochs: int | None = None, n_samples: int | None = None,
                     pairs: list[tuple[int, int]] | None = None, progress: bool = True,
                     train_fn: TrainFn | None = None) -> dict:
    """Train one ratio-only classifier per ordered pair (``ratio_pairs=[(p, q)]``) with the
    baseline recipe and report its test accuracy; by default all ``B(B-1)`` pairs."""
    from .bands import get_sensor
    from .models import get_preset

    train_fn = train_fn or _default_train_fn()
    sensor = get_sensor(get_preset(preset)["sensor"])
    order = table2_pair_order(sensor.n_bands)
    pairs = order if pairs is None else [tuple(p) for p in pairs]
    if epochs is None:
        epochs = RATIO_DEFAULT_EPOCHS.get(preset)
    published = dict(TABLE2_PUBLISHED) if sensor.name == "rededge-p" else {}
    rows = []
    t0 = time.perf_counter()
    for i, (p, q) in enumerate(pairs, 1):
        name = pair_names([(p, q)])[0]
        # normalisation statistics depend on the ratio pair, so the dataset is prepared per pair
        prepared = _prepare(train_fn, data, "ratio-only", preset, n_samples, ratio_pairs=[(p, q)])
        model, meta = _train(train_fn, "ratio-only", preset, data=data, seed=seed, epochs=epochs,
                             progress=False, n_samples=n_samples, prepared=prepared, ratio_pairs=[(p, q)])
        m = _test_metrics(model, meta, data, n_samples)
        ti = (meta or {}).get("train_info") or {}
        rows.append({"pair": [p, q], "name": name,
                     "band_names": pair_names([(p, q)], sensor)[0],
                     "accuracy": m["accuracy"], "f1": m["f1"], "n_test": m["n_test"],
                     "majority_class_accuracy": m["majority"], "epochs_run": ti.get("epochs_run"), "weights": _weights(meta),
                     "published_accuracy_pct": published.get(name)})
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
    head = "| " + " | ".join(["pair | acc (%)"] * ncols) + " |"
    sep = "|" + "---|---:|" * ncols
    lines = [head, sep]
    for i in range(0, len(cells), ncols):
        row = cells[i:i + ncols] + [("", "")] * (ncols - len(cells[i:i + ncols]))
        lines.append("| " + " | ".join(f"{n} | {a}" for n, a in row) + " |")
    return lines


def ratio_markdown(report: dict) -> str:
    """Table II layout: a 3-column grid of ``B1/B2 | acc`` cells (1-based band numbers) in the
    paper's order, ours beside the published grid, then a per-pair comparison table."""
    rows = report["results"]
    bands = ", ".join(f"B{i + 1} {b}" for i, b in enumerate(report["band_names"]))
    ep = report["epochs"] if report["epochs"] is not None else "recipe default"
    weights = sorted({r["weights"] for r in rows})
    lines = [f"## Single band-ratio classification accuracy (paper Table II layout)", "",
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
        lines += ["### Per pair", "", "| pair | bands | measured acc (%) | F1 | published acc (%) |",
                  "|---|---|---:|---:|---:|"]
        for r in rows:
            p = pub.get(r["name"])
            lines.append(f"| {r['name']} | {r['band_names']} | {100 * r['accuracy']:.1f} | {r['f1']:.3f} | "
                         f"{'-' if p is None else f'{p:.1f}'} |")
    lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- Table I + compute


def measure_latency(model, input_shape, *, threads: int = 1, runs: int = 7, warmup: int = 2) -> dict:
    """Eager fp32 latency of one forward pass at batch 1, in-process, ``threads`` intra-op
    threads (restored afterwards): median and all runs in ms."""
    import torch
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model.eval()
        x = torch.rand(1, *tuple(input_shape)[1:])
        times = []
        with torch.inference_mode():
            for i in range(warmup + runs):
                t = time.perf_counter()
                model(x)
                dt = (time.perf_counter() - t) * 1e3
                if i >= warmup:
                    times.append(dt)
    finally:
        torch.set_num_threads(prev)
    return {"median_ms": float(statistics.median(times)), "runs_ms": [round(t, 3) for t in times],
            "threads": threads, "batch": 1, "n_runs": runs, "warmup": warmup}


def _mean_std(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def paper_protocol(preset: str = "tiny", *, data: str = "synthetic", seeds=PAPER_SEEDS,
                   epochs: int | None = None, archs: list[str] | None = None,
                   n_samples: int | None = None, latency_runs: int = 7, progress: bool = True,
                   train_fn: TrainFn | None = None) -> dict:
    """Train every architecture with every seed (the paper's recipe per architecture), report test
    accuracy and macro F1 per run and mean +- std (sample std, ddof=1) per architecture; params,
    GFLOPs (fvcore) and measured eager fp32 latency at 1 thread."""
    from .complexity import model_record
    from .hostinfo import cpu_model
    from .models import PUBLISHED, list_models

    train_fn = train_fn or _default_train_fn()
    archs = list(archs or list_models())
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise BadInput("--seeds needs at least one seed")
    if len(set(seeds)) != len(seeds):
        raise BadInput(f"--seeds has duplicates: {seeds}")
    runs, table1, compute = [], [], []
    total, k = len(archs) * len(seeds), 0
    # one load and split for all runs (the split depends on the data only; all four architectures
    # take the preset's default ratio pairs, so their normalisation statistics are the same)
    prepared = _prepare(train_fn, data, archs[0], preset, n_samples)
    for arch in archs:
        accs, f1s, last_model, weights = [], [], None, set()
        for seed in seeds:
            k += 1
            t = time.perf_counter()
            model, meta = _train(train_fn, arch, preset, data=data, seed=seed, epochs=epochs,
                                 progress=False, n_samples=n_samples, prepared=prepared)
            m = _test_metrics(model, meta, data, n_samples)
            ti = (meta or {}).get("train_info") or {}
            weights.add(_weights(meta))
            runs.append({"arch": arch, "seed": seed, "accuracy": m["accuracy"], "f1": m["f1"],
                         "n_test": m["n_test"], "majority_class_accuracy": m["majority"],
                         "epochs_run": ti.get("epochs_run"),
                         "train_seconds": round(time.perf_counter() - t, 2)})
            accs.append(m["accuracy"])
            f1s.append(m["f1"])
            last_model = model
            _log(progress, f"[{k}/{total}] {arch} seed {seed}: accuracy {100 * m['accuracy']:.1f} %, "
                           f"F1 {m['f1']:.3f} ({time.perf_counter() - t:.0f} s)")
        am, asd = _mean_std(accs)
        fm, fsd = _mean_std(f1s)
        pa = PUBLISHED["accuracy_pct"].get(arch)
        pf = PUBLISHED["f1"].get(arch)
        table1.append({"arch": arch, "seeds": seeds, "accuracy_mean": am, "accuracy_std": asd,
                       "f1_mean": fm, "f1_std": fsd, "weights": "/".join(sorted(weights)),
                       "published_accuracy_pct": list(pa) if pa else None,
                       "published_f1": list(pf) if pf else None})
        rec = model_record(arch, preset)
        lat = measure_latency(last_model, rec["input_shape"], threads=1, runs=latency_runs)
        pg = PUBLISHED["gflops"].get(arch)
        compute.append({"arch": arch, "params": rec["params"], "gflops": rec["gflops"],
                        "n_ratios": rec["n_ratios"], "input_shape": rec["input_shape"],
                        "latency_ms_1thread": lat["median_ms"], "latency": lat,
                        "published_params_m": PUBLISHED["params_m"].get(arch),
                        "published_gflops": list(pg) if isinstance(pg, tuple) else pg,
                        "published_latency_ms_1thread": PUBLISHED["latency_ms"].get(arch, {}).get("1")})
    return {"schema_version": SCHEMA_VERSION, "experiment": "paper protocol (Table I + computational aspects)",
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "preset": preset, "data": data, "seeds": seeds, "epochs": epochs, "n_samples": n_samples,
            "std": "sample standard deviation over seeds (ddof=1); 0 with one seed",
            "host_cpu": cpu_model(), "runs": runs, "table1": table1, "computational": compute,
            "published": {"label": PUBLISHED_LABEL, "cpu": PUBLISHED["cpu"],
                          "accuracy_pct": {a: list(v) for a, v in PUBLISHED["accuracy_pct"].items()},
                          "f1": {a: list(v) for a, v in PUBLISHED["f1"].items()},
                          "params_m": PUBLISHED["params_m"],
                          "gflops": {a: list(v) if isinstance(v, tuple) else v
                                     for a, v in PUBLISHED["gflops"].items()},
                          "latency_ms": PUBLISHED["latency_ms"]}}


def _majority_note(rows: list[dict]) -> list[str]:
    maj = sorted({round(100 * r["majority_class_accuracy"], 1) for r in rows
                  if r.get("majority_class_accuracy") is not None})
    if not maj:
        return []
    n_at = sum(1 for r in rows if r.get("majority_class_accuracy") is not None
               and abs(r["accuracy"] - r["majority_class_accuracy"]) < 1e-9)
    note = (f"Majority-class baseline on this test split: {'/'.join(f'{m:.1f}' for m in maj)} %"
            f"; {n_at} of {len(rows)} models score exactly that (likely predicting one class: train longer).")
    return [note, ""]


def _pm(mean, std, scale=1.0, nd=2):
    return f"{scale * mean:.{nd}f} +- {scale * std:.{nd}f}"


def paper_markdown(report: dict) -> str:
    ep = report["epochs"] if report["epochs"] is not None else "recipe default"
    seeds = ", ".join(str(s) for s in report["seeds"])
    lines = [f"## Table I: classification results (preset `{report['preset']}`, data `{report['data']}`)", "",
             f"Measured here: seeds {seeds}, epochs {ep}; mean +- sample std over seeds. "
             f"Published figures: {report['published']['label']} (oil-on-soil).", ""]
    if report["data"] == "synthetic":
        lines += ["*Synthetic scenes: not comparable with the published accuracies, which are on real data.*", ""]
    lines += _majority_note(report["runs"])
    lines += ["| method | accuracy (%) | F1 | published accuracy (%) | published F1 |",
              "|---|---:|---:|---:|---:|"]
    for r in report["table1"]:
        pa, pf = r["published_accuracy_pct"], r["published_f1"]
        lines.append(f"| {r['arch']} | {_pm(r['accuracy_mean'], r['accuracy_std'], 100)} | "
                     f"{_pm(r['f1_mean'], r['f1_std'], 1, 3)} | "
                     f"{'-' if not pa else f'{pa[0]:.2f} +- {pa[1]:.2f}'} | "
                     f"{'-' if not pf else f'{pf[0]:.3f} +- {pf[1]:.2f}'} |")
    lines += ["", "Per run:", "", "| method | " + " | ".join(f"seed {s}" for s in report["seeds"]) + " |",
              "|---|" + "---:|" * len(report["seeds"])]
    for r in report["table1"]:
        cells = {x["seed"]: x for x in report["runs"] if x["arch"] == r["arch"]}
        lines.append(f"| {r['arch']} | " + " | ".join(
            f"{100 * cells[s]['accuracy']:.1f} % / {cells[s]['f1']:.3f}" for s in report["seeds"]) + " |")
    lines += ["", f"## Computational aspects (preset `{report['preset']}`)", "",
              f"Measured here on {report['host_cpu']}: params, fvcore GFLOPs (batch 1) and eager PyTorch "
              "fp32 latency at 1 thread, batch 1, median of "
              f"{report['computational'][0]['latency']['n_runs'] if report['computational'] else 0} in-process "
              f"runs. Published figures: {report['published']['label']} (`paper` size).", ""]
    lines += ["| method | params | GFLOPs | latency 1 thread (ms) | published params | published GFLOPs "
              "| published latency 1 thread (ms) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in report["computational"]:
        pp, pg, pl = r["published_params_m"], r["published_gflops"], r["published_latency_ms_1thread"]
        pgs = "-" if pg is None else (f"{pg[0]}-{pg[1]}" if isinstance(pg, list) else f"{pg}")
        if pp is None and r["arch"] == "concat-fusion":
            pps = "~2x single-stream"
            pgs = "~2x single-stream"
        else:
            pps = "-" if pp is None else f"{pp}M"
        lines.append(f"| {r['arch']} | {_fmt_params(r['params'])} | {r['gflops']:.4g} | "
                     f"{r['latency_ms_1thread']:.2f} | {pps} | {pgs} | {'-' if pl is None else pl} |")
    lines.append("")
    return "\n".join(lines)


def _fmt_params(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.1f}k"
