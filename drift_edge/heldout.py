"""Accuracy retention measured through the deploy session, on the export's held-out samples.

What ``drift-edge check`` judges an accuracy budget on: not the number a manifest claims, but a
measurement it makes itself, as it measures latency. The variant is loaded with
:func:`drift_edge.runtime.load` (contained, sha256-verified, the deploy session and its checks),
the fp32 reference is eager PyTorch rebuilt from the export's verified checkpoint behind the same
``Classifier``, and both run on the held-out side of the very dataset the export recorded
(``manifest.eval.data_spec`` for synthetic scenes, the captures' test split otherwise), the same
samples the export evaluated. The paired statistics are :func:`drift_edge.retention.compare`'s.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from .errors import BadInput

#: one held-out pass runs in batches of this many samples
BATCH = 64


def export_split(manifest: dict, split: str, **kw):
    """``(x, y, info)`` of one side (``"train"``, ``"val"``, ``"test"``) of the very dataset the
    export recorded (``manifest.eval``: its synthetic ``data_spec``, or the captures' path)."""
    from .data import load_split
    from .models.config import ModelConfig
    ev = manifest.get("eval") or {}
    data = ev.get("data") or "synthetic"
    spec = ev.get("data_spec") if data == "synthetic" else None
    if data == "synthetic" and not isinstance(spec, dict):
        raise BadInput(f"export {manifest.get('preset')}/{manifest.get('arch')} records no synthetic data_spec; "
                       "re-export it with this version to measure its accuracy")
    return load_split(data, ModelConfig.from_dict(manifest["config"]), split, seed=42, spec=spec, **kw)


def heldout_samples(manifest: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)``: the held-out samples the export was evaluated on."""
    ev = manifest.get("eval") or {}
    x, y, _ = export_split(manifest, "test")
    n = ev.get("n_samples")
    if isinstance(n, int) and 0 < n < len(y):     # the export's evenly spread subset (paper preset)
        pick = np.unique(np.linspace(0, len(y) - 1, n).round().astype(int))
        x, y = x[pick], y[pick]
    return np.ascontiguousarray(x, np.float32), np.asarray(y, np.int64)


def _logits(clf, x: np.ndarray, progress: str | None = None) -> np.ndarray:
    """``clf``'s logits on ``x``, :data:`BATCH` samples at a time (a bar on a terminal's stderr
    named ``progress``, when given)."""
    steps = range(0, len(x), BATCH)
    if progress and sys.stderr.isatty():
        from tqdm import tqdm
        steps = tqdm(steps, desc=progress, unit="batch", file=sys.stderr, leave=False)
    return np.concatenate([clf.logits(np.ascontiguousarray(x[i:i + BATCH])) for i in steps], 0)


def measure_retention(manifest_path, runtime: str, precision: str, *, tolerance_pts: float | None = None,
                      threads: int | None = None, samples=None, reference=None, allow_code: bool = False,
                      progress: bool = False) -> dict:
    """The retention of one deployed variant against fp32 PyTorch on the held-out samples, as
    ``drift_edge.retention.compare(...).to_dict()`` plus ``measured_by``. ``samples`` /
    ``reference`` (``(x, y)`` and the fp32 logits on them) are reused across the variants of one
    export."""
    from .artifacts import open_export
    from .bench.worker import eager_classifier
    from .retention import compare
    from .runtime import load
    export = open_export(manifest_path)
    if export.manifest.get("weights") == "random-init":
        raise BadInput(f"{export.manifest_path}: random-init weights have no accuracy to measure")
    x, y = samples if samples is not None else heldout_samples(export.manifest)
    ref = reference if reference is not None else _logits(eager_classifier(export.manifest_path, threads), x)
    clf = load(export.manifest_path, runtime=runtime, precision=precision, threads=threads, allow_failed=True,
               allow_code=allow_code)
    t0 = time.perf_counter()
    logits = _logits(clf, x, f"{export.manifest.get('arch')} {runtime}:{precision}" if progress else None)
    seconds = time.perf_counter() - t0
    out = compare(ref, logits, y, len(export.manifest["class_names"]), tolerance_pts=tolerance_pts).to_dict()
    out["measured_by"] = "drift-edge check: the deploy session on the export's held-out samples"
    out["eval_seconds"] = round(seconds, 3)
    out["eval_ms_per_sample"] = round(1000 * seconds / max(len(x), 1), 3)
    out["artifact_sha256"] = clf.artifact.sha256
    return out
