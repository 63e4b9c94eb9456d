"""Train the missing default checkpoints of several architectures side by side.

Training a ``tiny`` model is small convolutions and their gradients: on a 2-core host one
process with 2 threads keeps the cores ~65 % busy (measured on tiny DRIFT: 3 epochs in 10.4 s
with 2 threads, 13.2 s with 1). Two processes with one thread each train two architectures in
about the time of 1.35 of them, so ``drift-edge run`` trains its missing checkpoints this way
before anything is exported or timed (nothing else runs meanwhile, so no measurement shares the
cores with training). Each process trains exactly what :func:`drift_edge.train.ensure_checkpoint`
would (seed 42, the preset's recipe, the same data) and writes its checkpoint atomically; an
error in one is raised in the caller as it would have been in-process.
"""
from __future__ import annotations

import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

#: presets whose checkpoints ``run`` trains without the held-out pass (its export measures the same
#: model on the same side next: at edge size generating 2016 held-out scenes and evaluating them
#: costs 1-3 minutes per model on one core)
EVALUATE_TEST = {"edge": False}
#: presets whose training processes print their epoch lines (minutes per model, not seconds)
EPOCH_LINES = ("edge", "paper")
#: relative cost of one training epoch (measured at edge size, 2 threads: raw-only 0.65 s and DRIFT
#: 1.7 s per batch of 16); the longest start first so the last to finish is a short one
TRAIN_COST = {"drift": 2.6, "concat-fusion": 2.1, "ratio-only": 1.1, "raw-only": 1.0}


def _train_one(preset: str, arch: str, root: str, data: str, threads: int,
               recipe: str | None = None, progress: bool = False) -> tuple[str, str, float]:
    import torch

    from .telemetry import disable_telemetry
    disable_telemetry()
    torch.set_num_threads(threads)
    from .train import ensure_checkpoint
    t0 = time.perf_counter()
    path = ensure_checkpoint(preset, arch, root=root, data=data, progress=progress, recipe=recipe,
                             evaluate_test=EVALUATE_TEST.get(preset, True))
    return arch, str(path), time.perf_counter() - t0


def ensure_checkpoints(preset: str, archs, *, root="checkpoints", data: str = "synthetic", jobs: int | None = None,
                       progress: bool = True, train=_train_one, recipe: str | None = None) -> dict[str, Path]:
    """``{arch: checkpoint path}`` for ``archs``, training the missing ones, up to ``jobs`` at a
    time (default: one per usable core, at most one per missing checkpoint), the usable cores
    shared among them, longest first (DRIFT, concat-fusion: two encoders). ``train(preset, arch,
    root, data, threads, recipe, progress)`` runs in each child, a module-level function (it is
    pickled by name); ``recipe`` names the recipe (default the preset's); the children print their
    epoch lines on stderr where ``progress`` and the preset is slow to train (:data:`EPOCH_LINES`)."""
    from .hostinfo import core_counts
    from .train import default_checkpoint_path, ensure_checkpoint
    paths = {a: Path(default_checkpoint_path(preset, a, root)) for a in archs}
    missing = sorted((a for a, p in paths.items() if not p.is_file()), key=lambda a: -TRAIN_COST.get(a, 1))
    cores = core_counts()["cores_usable"]
    jobs = max(1, min(len(missing), cores, jobs if jobs is not None else max(1, cores)))
    if jobs <= 1 or len(missing) <= 1:
        for a in missing:
            ensure_checkpoint(preset, a, root=root, data=data, progress=progress, recipe=recipe,
                              evaluate_test=EVALUATE_TEST.get(preset, True))
        return paths
    threads = max(1, cores // jobs)
    if progress:
        print(f"training {len(missing)} checkpoint(s) ({', '.join(missing)}), {jobs} at a time with {threads} "
              f"thread(s) each", file=sys.stderr, flush=True)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        lines = progress and preset in EPOCH_LINES
        futures = [pool.submit(train, preset, a, str(root), data, threads, recipe, lines) for a in missing]
        try:
            for f in as_completed(futures):
                arch, path, seconds = f.result()
                if progress:
                    print(f"  trained {preset}/{arch} in {seconds:.0f} s -> {path}", file=sys.stderr, flush=True)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return paths
