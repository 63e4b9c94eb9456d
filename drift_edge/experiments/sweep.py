"""The architecture x seed loop written once (:func:`seed_sweep`): in process, or side by side
one process per run, resumable; its per-architecture summaries."""
from __future__ import annotations

import statistics
import time
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..errors import BadInput
from ..pretrain import EPOCH_LINES
from ..train import (Recipe, TrainData, default_checkpoint_path, dist_info, is_main_process, prepare, recipe_for,
                     train_model)
from .common import PAPER_SEEDS, TrainFn, _log, _test_metrics, _weights, check_seeds, mean_std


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
    from ..checkpoint import save_checkpoint
    from ..models import make_config
    from ..sweep_runs import RunTask, find_finished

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
                from ..checkpoint import load_checkpoint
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
    from ..data import synthetic_spec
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
    from ..sweep_runs import read_back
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

    from ..hostinfo import core_counts
    from ..pretrain import TRAIN_COST
    from ..sweep_runs import run_task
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
                        from ..checkpoint import load_checkpoint
                        model = load_checkpoint(meta["path"])[0]
                    done[(t.arch, t.seed)] = (meta, seconds, model)
                    _say_run(progress, k, len(tasks), t, meta, seconds)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    return done
