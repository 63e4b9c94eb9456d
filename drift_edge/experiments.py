"""The paper's experiments on a dataset: the single band-ratio study (Table II) and the main
protocol (four architectures x seeds 42, 7, 21: Table I and the computational figures).

The architecture x seed loop is written once, :func:`seed_sweep` (``drift-edge paper`` runs it
through :func:`paper_protocol`, ``drift-edge train`` directly); every run goes through
:func:`drift_edge.train.train_model` with the paper's recipe of its architecture. The published
figures sit next to ours, labelled as published (i7-10700, real oil-on-soil data), never mixed
with what was measured here.
"""
from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from . import mdtable
from .bands import all_ordered_pairs, pair_names
from .errors import BadInput
from .pretrain import EPOCH_LINES
from .train import (Recipe, TrainData, default_checkpoint_path, dist_info, is_main_process, prepare, recipe_for,
                    train_model)

__all__ = ["PAPER_SEEDS", "ArchSummary", "SeedRun", "Sweep", "check_seeds", "mean_std", "measure_latency",
           "paper_markdown", "paper_protocol", "ratio_experiment", "ratio_markdown", "seed_checkpoint_path",
           "seed_sweep", "summarize", "table2_pair_order"]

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

#: what trains one model: :func:`drift_edge.train.train_model`'s keyword signature
#: ``(arch, preset, *, recipe, data, prepared, seed, model_overrides, out, progress) -> (model, meta)``,
#: ``meta["metrics"]`` holding test ``accuracy`` and ``f1`` (``confusion_matrix``, ``n_test`` if known)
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


def mean_std(values: Iterable[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) of ``values``; the std of one value is 0."""
    v = [float(x) for x in values]
    if not v:
        raise ValueError("mean_std needs at least one value")
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else 0.0)


def check_seeds(seeds: Iterable[int]) -> list[int]:
    """``seeds`` as a list of distinct integers, at least one; else BadInput."""
    seeds = list(seeds)
    if not seeds:
        raise BadInput("--seeds needs at least one seed")
    if any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) for s in seeds):
        raise BadInput(f"--seeds must be integers, got {seeds}")
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise BadInput(f"--seeds has duplicates: {seeds}")
    return seeds


def _log(progress: bool, msg: str) -> None:
    if progress and is_main_process():
        print(msg, file=sys.stderr, flush=True)


def _weights(meta: dict) -> str:
    return (meta or {}).get("weights", "trained")


def _test_metrics(meta: dict) -> dict:
    """Test accuracy, F1, test size and majority-class accuracy of one training run's ``meta``."""
    m = (meta or {}).get("metrics") or {}
    if "accuracy" not in m or "f1" not in m:
        raise ValueError("a training function must report metrics.accuracy and metrics.f1 (test split)")
    cm = np.asarray(m.get("confusion_matrix") or [[0]])
    maj = float(cm.sum(1).max() / cm.sum()) if cm.sum() > 0 else None
    return {"accuracy": float(m["accuracy"]), "f1": float(m["f1"]), "n_test": m.get("n_test"), "majority": maj}


# --------------------------------------------------------------------------- architecture x seed


@dataclass(frozen=True)
class SeedRun:
    """One trained model of a sweep: its test metrics and where it was written."""
    arch: str
    seed: int
    accuracy: float
    f1: float
    n_test: int | None
    majority_class_accuracy: float | None
    epochs_run: int | None
    seconds_per_epoch: float | None
    train_seconds: float
    weights: str = "trained"
    checkpoint: str | None = None
    reused: str | None = None          # the finished checkpoint this run was read back from

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ArchSummary:
    """Mean +- sample std (ddof=1) over the seeds of one architecture."""
    arch: str
    seeds: tuple[int, ...]
    accuracy_mean: float
    accuracy_std: float
    f1_mean: float
    f1_std: float
    seconds_per_epoch: float | None
    epochs_run: tuple
    weights: str


def summarize(runs: Iterable[SeedRun]) -> list[ArchSummary]:
    """One :class:`ArchSummary` per architecture, in the order the runs first name them."""
    by: dict[str, list[SeedRun]] = {}
    for r in runs:
        by.setdefault(r.arch, []).append(r)
    out = []
    for arch, rs in by.items():
        am, asd = mean_std(r.accuracy for r in rs)
        fm, fsd = mean_std(r.f1 for r in rs)
        spe = [r.seconds_per_epoch for r in rs if r.seconds_per_epoch is not None]
        out.append(ArchSummary(arch, tuple(r.seed for r in rs), am, asd, fm, fsd,
                               statistics.fmean(spe) if spe else None, tuple(r.epochs_run for r in rs),
                               "/".join(sorted({r.weights for r in rs}))))
    return out


@dataclass
class Sweep:
    """What :func:`seed_sweep` trained: every run, the first seed's model of each architecture
    (what its default checkpoint holds) and the first run's ``train_info`` (data, split sizes)."""
    runs: list[SeedRun]
    models: dict[str, Any] = field(repr=False)
    train_info: dict = field(repr=False)

    def summaries(self) -> list[ArchSummary]:
        return summarize(self.runs)


def seed_checkpoint_path(root, preset: str, arch: str, seed: int) -> Path:
    """``<root>/<preset>/<arch>.seed<S>.safetensors``: one run of a sweep."""
    return Path(root) / preset / f"{arch}.seed{seed}.safetensors"


def seed_sweep(preset: str, *, archs: Iterable[str], seeds: Iterable[int] = PAPER_SEEDS,
               recipes: Mapping[str, Recipe] | None = None, data: TrainData | None = None,
               model_overrides: Mapping[str, Any] | None = None, checkpoints=None, progress: bool = True,
               train_fn: TrainFn | None = None, jobs: int = 1, resume: bool = False,
               write_default: bool = True) -> Sweep:
    """Train every architecture with every seed, all on one split of ``data``.

    ``recipes``: per architecture (default :func:`drift_edge.train.recipe_for` ``(arch, preset)``,
    the paper's). ``checkpoints``: a root folder: each run is written to
    :func:`seed_checkpoint_path` and, with ``write_default``, each architecture's first seed also
    to its default checkpoint ``<root>/<preset>/<arch>.safetensors`` (rank 0 only under torchrun);
    ``None`` writes nothing. ``resume`` (with ``checkpoints``): a run whose checkpoint made by the
    same recipe, seed and data is there is read back, not trained (:mod:`drift_edge.sweep_runs`;
    a seed checkpoint made otherwise: BadInput before any work). ``jobs`` > 1: that many runs at
    once in separate processes, the cores shared among them (not under torchrun, not with a
    ``train_fn``). ``progress``: a line per run (and per epoch) on stderr. ``train_fn``: see
    :data:`TrainFn`; one that is not ``train_model`` loads its own data and is never resumed."""
    from .checkpoint import save_checkpoint
    from .models import make_config
    from .sweep_runs import RunTask, find_finished

    archs, seeds = list(archs), check_seeds(seeds)
    if not archs:
        raise BadInput("no architecture to train")
    data = data or TrainData()
    overrides = dict(model_overrides or {})
    recipes = {a: (recipes or {}).get(a) or recipe_for(a, preset) for a in archs}
    real = train_fn is None or train_fn is train_model
    train_fn = train_fn or train_model
    cfg = make_config(archs[0], preset, **overrides)
    spec = _data_spec(data, cfg)
    tasks = []
    for arch in archs:
        for seed in seeds:
            out = seed_checkpoint_path(checkpoints, preset, arch, seed) if checkpoints is not None else None
            reuse = None
            if resume and real and out is not None:
                reuse = find_finished(out, default_checkpoint_path(preset, arch, checkpoints),
                                      recipe=recipes[arch].to_dict(), seed=seed, data_spec=spec, source=data.source)
            tasks.append(RunTask(arch, seed, None if out is None else str(out), reuse))
    if real and jobs > 1 and dist_info()[0] == 1 and len(tasks) > 1:
        done = _side_by_side(tasks, preset, recipes, data, overrides, jobs, progress)
    else:
        done = _in_process(tasks, preset, recipes, data, overrides, cfg, train_fn, real, progress)
    runs, models, info = [], {}, {}
    for t in tasks:
        meta, seconds, model = done[(t.arch, t.seed)]
        m, ti = _test_metrics(meta), (meta or {}).get("train_info") or {}
        if t.arch not in models:
            if model is None:
                from .checkpoint import load_checkpoint
                model = load_checkpoint(meta["path"])[0]
            models[t.arch] = model
            info = info or ti
            default = default_checkpoint_path(preset, t.arch, checkpoints) if checkpoints is not None else None
            if write_default and default is not None and is_main_process() and meta.get("reused") != str(default):
                save_checkpoint(default, model, metrics=meta.get("metrics"), train_info=ti)
        runs.append(SeedRun(t.arch, t.seed, m["accuracy"], m["f1"], m["n_test"], m["majority"], ti.get("epochs_run"),
                            ti.get("seconds_per_epoch"), round(seconds, 2), _weights(meta),
                            meta.get("reused") or t.out, meta.get("reused")))
    return Sweep(runs, models, info)


def _data_spec(data: TrainData, cfg) -> dict | None:
    """The synthetic split's spec the runs train on (None for captures)."""
    if data.source != "synthetic":
        return None
    from .data import synthetic_spec
    return synthetic_spec(cfg, n_train=data.n_samples, n_test=data.n_test, seed=data.seed,
                          difficulty=data.difficulty, n_val=data.n_val)


def _say_run(progress: bool, k: int, total: int, t, meta: dict, seconds: float) -> None:
    m = _test_metrics(meta)
    how = f"read back from {meta['reused']}" if meta.get("reused") else f"{seconds:.0f} s"
    _log(progress, f"[{k}/{total}] {t.arch} seed {t.seed}: accuracy {100 * m['accuracy']:.1f} %, "
                   f"F1 {m['f1']:.3f} ({how})")


def _in_process(tasks, preset, recipes, data, overrides, cfg, train_fn, real, progress) -> dict:
    """Every run in this process, on one load and split of the data (the split depends on the
    data only, and all architectures of a preset take the same bands and ratio pairs, hence the
    same normalisation statistics)."""
    from .sweep_runs import read_back
    prepared = prepare(data, cfg) if real else None
    done = {}
    for k, t in enumerate(tasks, 1):
        start = time.perf_counter()
        if real and t.reuse is not None:
            meta, model = read_back(t, preset, data, overrides, prepared)
        else:
            model, meta = train_fn(t.arch, preset, recipe=recipes[t.arch], data=data, prepared=prepared, seed=t.seed,
                                   model_overrides=overrides, out=None if t.out is None else Path(t.out),
                                   progress=progress)
        seconds = time.perf_counter() - start
        done[(t.arch, t.seed)] = (meta, seconds, model)
        _say_run(progress, k, len(tasks), t, meta, seconds)
    return done


def _side_by_side(tasks, preset, recipes, data, overrides, jobs, progress) -> dict:
    """The runs ``jobs`` at a time in separate processes (:mod:`drift_edge.sweep_runs`), the
    costliest first; children without an output write to a temporary root the models are read
    back from."""
    import multiprocessing
    import tempfile
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from dataclasses import replace

    from .hostinfo import core_counts
    from .pretrain import TRAIN_COST
    from .sweep_runs import run_task
    cores = core_counts()["cores_usable"]
    jobs = max(1, min(jobs, cores, len(tasks)))
    threads = max(1, cores // jobs)
    order = sorted(tasks, key=lambda t: (t.reuse is not None, -TRAIN_COST.get(t.arch, 1)))
    first = {}
    for t in tasks:                     # the run whose model the sweep keeps, per architecture
        first.setdefault(t.arch, t.seed)
    _log(progress, f"{len(tasks)} runs ({sum(t.reuse is not None for t in tasks)} read back), {jobs} at a time "
                   f"with {threads} thread(s) each")
    done = {}
    with tempfile.TemporaryDirectory(prefix="drift-edge-sweep-") as tmp:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {}
            for t in order:
                t = t if t.out is not None or t.reuse is not None else replace(
                    t, out=str(seed_checkpoint_path(tmp, preset, t.arch, t.seed)))
                futures[pool.submit(run_task, t, preset, recipe=recipes[t.arch].to_dict(), data=data,
                                    overrides=overrides, threads=threads, progress=progress and preset in EPOCH_LINES)] = t
            try:
                for k, f in enumerate(as_completed(futures), 1):
                    t = futures[f]
                    meta, seconds = f.result()
                    model = None
                    if first[t.arch] == t.seed and str(meta.get("path") or "").startswith(tmp):   # before it goes
                        from .checkpoint import load_checkpoint
                        model = load_checkpoint(meta["path"])[0]
                    done[(t.arch, t.seed)] = (meta, seconds, model)
                    _say_run(progress, k, len(tasks), t, meta, seconds)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    return done


# --------------------------------------------------------------------------- Table II


def ratio_experiment(preset: str = "tiny", *, data: str = "synthetic", seed: int = 42,
                     epochs: int | None = None, n_samples: int | None = None,
                     pairs: list[tuple[int, int]] | None = None, progress: bool = True,
                     train_fn: TrainFn | None = None) -> dict:
    """Train one ratio-only classifier per ordered pair (``ratio_pairs=[(p, q)]``) with the
    baseline recipe and report its test accuracy; by default all ``B(B-1)`` pairs."""
    from .bands import get_sensor
    from .models import get_preset, make_config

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


def _published_pair(v) -> list | None:
    return list(v) if v else None


def paper_protocol(preset: str = "tiny", *, data: str = "synthetic", seeds=PAPER_SEEDS,
                   epochs: int | None = None, archs: list[str] | None = None,
                   n_samples: int | None = None, latency_runs: int = 7, progress: bool = True,
                   train_fn: TrainFn | None = None, difficulty: str = "hard", recipe: str | None = None,
                   checkpoints=None, jobs: int = 1) -> dict:
    """Train every architecture with every seed (:func:`seed_sweep`, the preset's recipe per
    architecture), report test accuracy and macro F1 per run and mean +- std (sample std, ddof=1)
    per architecture; params, GFLOPs (fvcore) and measured eager fp32 latency at 1 thread of the
    first seed's model. ``checkpoints``: each run is written to its seed checkpoint there and a
    finished one is read back (resume; the default checkpoint of the same recipe and seed counts);
    ``jobs``: runs side by side."""
    from .complexity import model_record
    from .hostinfo import cpu_model
    from .models import PUBLISHED, list_models

    t0 = time.perf_counter()
    archs = list(archs or list_models())
    seeds = check_seeds(seeds)
    recipes = {a: recipe_for(a, preset, recipe, epochs=epochs) for a in archs}
    sweep = seed_sweep(preset, archs=archs, seeds=seeds, recipes=recipes,
                       data=TrainData(data, n_samples, difficulty=difficulty), progress=progress,
                       train_fn=train_fn, checkpoints=checkpoints, resume=checkpoints is not None,
                       write_default=False, jobs=jobs)
    table1, compute = [], []
    for s in sweep.summaries():
        table1.append({"arch": s.arch, "seeds": list(s.seeds), "accuracy_mean": s.accuracy_mean,
                       "accuracy_std": s.accuracy_std, "f1_mean": s.f1_mean, "f1_std": s.f1_std,
                       "weights": s.weights,
                       "published_accuracy_pct": _published_pair(PUBLISHED["accuracy_pct"].get(s.arch)),
                       "published_f1": _published_pair(PUBLISHED["f1"].get(s.arch))})
        rec = model_record(s.arch, preset)
        lat = measure_latency(sweep.models[s.arch], rec["input_shape"], threads=1, runs=latency_runs)
        pg = PUBLISHED["gflops"].get(s.arch)
        compute.append({"arch": s.arch, "params": rec["params"], "gflops": rec["gflops"],
                        "n_ratios": rec["n_ratios"], "input_shape": rec["input_shape"],
                        "latency_ms_1thread": lat["median_ms"], "latency": lat,
                        "published_params_m": PUBLISHED["params_m"].get(s.arch),
                        "published_gflops": list(pg) if isinstance(pg, tuple) else pg,
                        "published_latency_ms_1thread": PUBLISHED["latency_ms"].get(s.arch, {}).get("1")})
    runs = [{k: v for k, v in r.to_dict().items() if k != "checkpoint"} for r in sweep.runs]
    return {"schema_version": SCHEMA_VERSION, "experiment": "paper protocol (Table I + computational aspects)",
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "seconds": round(time.perf_counter() - t0, 1), "jobs": jobs,
            "recipes": {a: r.name for a, r in recipes.items()},
            "preset": preset, "data": data, "difficulty": difficulty, "seeds": seeds, "epochs": epochs, "n_samples": n_samples,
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


def _published_pm(v, nd_mean: int, nd_std: int = 2) -> str:
    return "-" if not v else f"{v[0]:.{nd_mean}f} +- {v[1]:.{nd_std}f}"


def _published_compute(r: dict) -> tuple[str, str, str]:
    pp, pg, pl = r["published_params_m"], r["published_gflops"], r["published_latency_ms_1thread"]
    if pp is None and r["arch"] == "concat-fusion":
        return "~2x single-stream", "~2x single-stream", "-" if pl is None else str(pl)
    pgs = "-" if pg is None else (f"{pg[0]}-{pg[1]}" if isinstance(pg, list) else f"{pg}")
    return ("-" if pp is None else f"{pp}M"), pgs, ("-" if pl is None else str(pl))


def paper_markdown(report: dict) -> str:
    ep = report["epochs"] if report["epochs"] is not None else "recipe default"
    seeds = ", ".join(str(s) for s in report["seeds"])
    lines = [f"## Table I: classification results (preset `{report['preset']}`, data `{report['data']}`)", "",
             f"Measured here: seeds {seeds}, epochs {ep}; mean +- sample std over seeds. "
             f"Published figures: {report['published']['label']} (oil-on-soil).", ""]
    if report["data"] == "synthetic":
        lines += ["*Synthetic scenes: not comparable with the published accuracies, which are on real data.*", ""]
    lines += _majority_note(report["runs"])
    lines.append(mdtable.markdown(
        ["method", "accuracy (%)", "F1", "published accuracy (%)", "published F1"],
        [[r["arch"], _pm(r["accuracy_mean"], r["accuracy_std"], 100), _pm(r["f1_mean"], r["f1_std"], 1, 3),
          _published_pm(r["published_accuracy_pct"], 2), _published_pm(r["published_f1"], 3)]
         for r in report["table1"]], align="lrrrr"))
    per_run = []
    for r in report["table1"]:
        cells = {x["seed"]: x for x in report["runs"] if x["arch"] == r["arch"]}
        per_run.append([r["arch"]] + [_run_cell(cells[s]) for s in report["seeds"]])
    lines += ["", "Per run (test accuracy / F1, epochs run):", "",
              mdtable.markdown(["method"] + [f"seed {s}" for s in report["seeds"]], per_run,
                               align="l" + "r" * len(report["seeds"]))]
    lines += _provenance(report)
    n_runs = report["computational"][0]["latency"]["n_runs"] if report["computational"] else 0
    lines += ["", f"## Computational aspects (preset `{report['preset']}`)", "",
              f"Measured here on {report['host_cpu']}: params, fvcore GFLOPs (batch 1) and eager PyTorch "
              f"fp32 latency at 1 thread, batch 1, median of {n_runs} in-process runs. "
              f"Published figures: {report['published']['label']} (`paper` size).", ""]
    lines.append(mdtable.markdown(
        ["method", "params", "GFLOPs", "latency 1 thread (ms)", "published params", "published GFLOPs",
         "published latency 1 thread (ms)"],
        [[r["arch"], _fmt_params(r["params"]), f"{r['gflops']:.4g}", f"{r['latency_ms_1thread']:.2f}",
          *_published_compute(r)] for r in report["computational"]], align="lrrrrrr"))
    lines.append("")
    return "\n".join(lines)


def _run_cell(run: dict) -> str:
    cell = f"{100 * run['accuracy']:.1f} % / {run['f1']:.3f}"
    if run.get("epochs_run") is not None:
        cell += f", {run['epochs_run']} ep"
    return cell + (" (read back)" if run.get("reused") else "")


def _provenance(report: dict) -> list[str]:
    """How the table was made: recipes, held-out size, wall time, runs read back."""
    out = []
    recipes = report.get("recipes") or {}
    if recipes:
        out.append("Recipes: " + ", ".join(f"{a} `{n}`" for a, n in recipes.items()) + ".")
    n_test = sorted({r.get("n_test") for r in report["runs"] if r.get("n_test")})
    if n_test:
        out.append(f"Held-out samples per run: {'/'.join(map(str, n_test))}.")
    if report.get("seconds") is not None:
        back = [f"{r['arch']} seed {r['seed']}" for r in report["runs"] if r.get("reused")]
        out.append(f"Wall time {report['seconds'] / 60:.1f} min on {report['host_cpu']}, "
                   f"{report.get('jobs', 1)} run(s) at a time"
                   + (f"; read back from finished checkpoints of the same recipe, seed and data, not trained in "
                      f"it: {', '.join(back)}" if back else "") + ".")
    return ["", *out] if out else []


def _fmt_params(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.1f}k"
