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


def _train_one(preset: str, arch: str, root: str, data: str, threads: int) -> tuple[str, str, float]:
    import torch

    from .telemetry import disable_telemetry
    disable_telemetry()
    torch.set_num_threads(threads)
    from .train import ensure_checkpoint
    t0 = time.perf_counter()
    path = ensure_checkpoint(preset, arch, root=root, data=data, progress=False)
    return arch, str(path), time.perf_counter() - t0


def ensure_checkpoints(preset: str, archs, *, root="checkpoints", data: str = "synthetic", jobs: int | None = None,
                       progress: bool = True, train=_train_one) -> dict[str, Path]:
    """``{arch: checkpoint path}`` for ``archs``, training the missing ones, up to ``jobs`` at a
    time (default: one per usable core, at most one per missing checkpoint), the usable cores
    shared among them. ``train(preset, arch, root, data, threads)`` runs in each child (a
    module-level function: it is pickled by name)."""
    from .hostinfo import core_counts
    from .train import default_checkpoint_path, ensure_checkpoint
    paths = {a: Path(default_checkpoint_path(preset, a, root)) for a in archs}
    missing = [a for a, p in paths.items() if not p.is_file()]
    cores = core_counts()["cores_usable"]
    jobs = max(1, min(len(missing), cores, jobs if jobs is not None else max(1, cores)))
    if jobs <= 1 or len(missing) <= 1:
        for a in missing:
            ensure_checkpoint(preset, a, root=root, data=data, progress=progress)
        return paths
    threads = max(1, cores // jobs)
    if progress:
        print(f"training {len(missing)} checkpoint(s) ({', '.join(missing)}), {jobs} at a time with {threads} "
              f"thread(s) each", file=sys.stderr, flush=True)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = [pool.submit(train, preset, a, str(root), data, threads) for a in missing]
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
