"""The runs of a seed sweep (:func:`drift_edge.experiments.seed_sweep`): which can be read back
from a checkpoint instead of trained, and one run in its own process.

- **Resume.** A run is finished when a checkpoint made by the same recipe, seed and data is there:
  its seed checkpoint ``<root>/<preset>/<arch>.seed<S>.safetensors``, or the default checkpoint
  ``<root>/<preset>/<arch>.safetensors`` when that one was trained with this seed (``drift-edge
  run`` trains seed 42 with the preset's recipe, the first seed of the paper's protocol). Such a
  run is read back, its held-out side evaluated if its checkpoint does not hold that figure. A seed
  checkpoint made otherwise would be overwritten: refused before any work.
- **Side by side.** On a 2-core host two training processes with one thread each train two models
  in about the time of 1.35 of them (:mod:`drift_edge.pretrain`); a sweep's runs go the same way,
  each child training exactly what :func:`drift_edge.train.train_model` would in-process (its own
  load of the same data; the split depends on the data only) and writing its checkpoint.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import BadInput

__all__ = ["RunTask", "find_finished", "read_back", "run_task", "same_training"]


@dataclass(frozen=True)
class RunTask:
    """One (architecture, seed) of a sweep: where it is written, and the finished checkpoint it is
    read back from instead (``reuse``), if any."""
    arch: str
    seed: int
    out: str | None
    reuse: str | None = None


def _canonical(d: Any) -> str:
    return json.dumps(d, sort_keys=True, default=str)


def same_training(train_info: dict | None, *, recipe: dict, seed: int, data_spec: dict | None,
                  source: str) -> bool:
    """Whether a checkpoint's ``train_info`` records this recipe, seed and data (the synthetic
    split's spec, or the same captures path)."""
    ti = train_info or {}
    if ti.get("seed") != seed or _canonical(ti.get("recipe")) != _canonical(json.loads(_canonical(recipe))):
        return False
    if data_spec is not None:
        return _canonical(ti.get("data_spec")) == _canonical(data_spec)
    return ti.get("data_spec") is None and ti.get("data") == source


def find_finished(seed_path: Path | None, default_path: Path | None, **same) -> str | None:
    """The checkpoint a run is read back from (:func:`same_training` ``(**same)``): its seed
    checkpoint, else the default one; ``None`` when neither matches. A seed checkpoint of another
    training raises BadInput (the run would overwrite it)."""
    from .checkpoint import read_checkpoint
    if seed_path is not None and seed_path.is_file():
        meta = read_checkpoint(seed_path)[1]
        if same_training(meta.get("train_info"), **same):
            return str(seed_path)
        ti = meta.get("train_info") or {}
        raise BadInput(f"{seed_path} was trained otherwise (recipe {ti.get('recipe_name', '?')}, seed "
                       f"{ti.get('seed')}, other settings or data) and this sweep would overwrite it; move it away "
                       "or pass another --checkpoints-root")
    if default_path is not None and default_path.is_file():
        if same_training(read_checkpoint(default_path)[1].get("train_info"), **same):
            return str(default_path)
    return None


def run_task(task: RunTask, preset: str, *, recipe: dict, data, overrides: dict, threads: int | None,
             progress: bool, prepared=None) -> tuple[dict, float]:
    """Train ``task`` (:func:`drift_edge.train.train_model`, writing ``task.out``) or read it back
    from ``task.reuse``; returns ``(meta, seconds)`` with ``meta["metrics"]`` the held-out figures
    and ``meta["reused"]`` the checkpoint read back (None when trained). ``threads``: set first
    (a child process); ``prepared``: the sweep's loaded data, where there is one."""
    import torch

    from .telemetry import disable_telemetry
    from .train import Recipe, train_model
    disable_telemetry()
    if threads is not None:
        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    if task.reuse is None:
        _model, meta = train_model(task.arch, preset, recipe=Recipe.from_dict(recipe), data=None if prepared is not None else data,
                                   prepared=prepared, seed=task.seed, model_overrides=overrides, out=task.out,
                                   progress=progress)
        return {"metrics": meta["metrics"], "train_info": meta["train_info"], "path": meta.get("path"),
                "reused": None}, time.perf_counter() - t0
    return read_back(task, preset, data, overrides, prepared)[0], time.perf_counter() - t0


def read_back(task: RunTask, preset: str, data, overrides: dict, prepared=None) -> tuple[dict, Any]:
    """``(meta, model)`` of a finished run: its figures, its held-out side evaluated when the
    checkpoint has none (``drift-edge run`` trains without that pass: its export measures it)."""
    from .checkpoint import load_checkpoint
    from .models import make_config
    from .train import evaluate_arrays, prepare
    model, meta = load_checkpoint(task.reuse)
    metrics = {k: v for k, v in (meta.get("metrics") or {}).items() if k != "note"}
    if "accuracy" not in metrics or "f1" not in metrics:
        from .data import side_view
        d = prepared if prepared is not None else prepare(data, make_config(task.arch, preset, **overrides))
        test = evaluate_arrays(model, side_view(d.x, d.test), d.y[d.test])
        metrics.update(accuracy=test["accuracy"], f1=test["f1"], confusion_matrix=test["confusion_matrix"],
                       n_test=test["n_samples"], split="test", evaluated=True)
    return {"metrics": metrics, "train_info": meta.get("train_info") or {}, "path": task.reuse,
            "reused": task.reuse}, model
