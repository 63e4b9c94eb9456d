"""What the experiments share: the seeds and labels of the protocol, the statistics of a seed
sweep (mean and sample std), and reading one training run's test metrics."""
from __future__ import annotations

import statistics
import sys
from collections.abc import Callable, Iterable

import numpy as np

from ..errors import BadInput
from ..train import is_main_process

SCHEMA_VERSION = 1
PUBLISHED_LABEL = "published, i7-10700 / real data"
PAPER_SEEDS = (42, 7, 21)

#: what trains one model: :func:`drift_edge.train.train_model`'s keyword signature
#: ``(arch, preset, *, recipe, data, prepared, seed, model_overrides, out, progress) -> (model, meta)``,
#: ``meta["metrics"]`` holding test ``accuracy`` and ``f1`` (``confusion_matrix``, ``n_test`` if known)
TrainFn = Callable[..., tuple]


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
