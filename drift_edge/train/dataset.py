"""What a model trains on (:class:`TrainData`) and that data loaded and split once
(:class:`Prepared`): train, validation and held-out sides, and the normalisation statistics."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BadInput


@dataclass(frozen=True)
class TrainData:
    """What a model is trained on: ``"synthetic"`` (the acquisition-model scenes of the model's
    sensor) or a captures path. For synthetic data: the training side's size ``n_samples`` and the
    held-out side's ``n_test`` (``None``: the preset's defaults,
    ``drift_edge.data.DEFAULT_SPLIT_SIZES``; the sides come from disjoint sessions), the
    validation side's ``n_val`` (``None``: the preset's, ``DEFAULT_VAL_SIZES``; 0: validation
    carved from the training side by sequence), the generator seed and the scene ``difficulty``
    (``"hard"``, the default, or ``"easy"``). Captures ignore the sizes of the sides."""
    source: str = "synthetic"
    n_samples: int | None = None
    seed: int = 42
    n_test: int | None = None
    difficulty: str = "hard"
    n_val: int | None = None

    def __post_init__(self):
        from ..data import DIFFICULTY_NAMES, check_n_samples, check_n_val
        for k in ("n_samples", "n_test"):
            if getattr(self, k) is not None:
                check_n_samples(getattr(self, k), what=k)
        if self.n_val is not None:
            check_n_val(self.n_val)
        if self.difficulty not in DIFFICULTY_NAMES:
            raise BadInput(f"difficulty must be one of {', '.join(DIFFICULTY_NAMES)}, got {self.difficulty!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2 ** 32:
            raise BadInput(f"data seed must be an integer in 0..{2 ** 32 - 1}, got {self.seed!r}")
        if self.source != "synthetic" and not Path(self.source).exists():
            raise BadInput(f"data {self.source} does not exist (--data: 'synthetic' or a captures path)")


@dataclass(frozen=True, eq=False)
class Prepared:
    """A dataset loaded and split once (:func:`prepare`, :func:`prepare_arrays`), reused by many
    :func:`train_model` calls: the split depends on the data only, the normalisation statistics
    on the data and the model's bands, input size and ratio pairs (``inputs``)."""
    x: np.ndarray                 # [N, B, H, W] float32, the whole dataset
    y: np.ndarray                 # [N] int64, in the order of class_names
    sequences: np.ndarray         # [N] sequence id per sample (the split keeps sequences whole)
    class_names: tuple[str, ...]
    source: str                   # what was loaded, e.g. "synthetic:oil-on-soil(n=96,seed=42)"
    fit: np.ndarray               # indices: train split minus the validation carve-out
    val: np.ndarray
    test: np.ndarray
    stats: dict = field(repr=False)   # band_mean, band_std, ratio_mean, ratio_std of the train split
    inputs: tuple = ()            # (sensor, input_size, ratio_pairs, eps, ratio_clamp) the stats are for
    data: TrainData | None = None     # None: in-memory arrays
    spec: dict | None = None          # synthetic data: what regenerates it exactly (train_info["data_spec"])


def _inputs_of(cfg) -> tuple:
    return (cfg.sensor, tuple(cfg.input_size), tuple(map(tuple, cfg.ratio_pairs)), cfg.eps, cfg.ratio_clamp)


def prepare_arrays(x: np.ndarray, y: np.ndarray, sequences: np.ndarray, class_names, cfg, *,
                   source: str = "arrays", data: TrainData | None = None) -> Prepared:
    """Split in-memory data the way every run is split (train/test by sequence, stratified 80/20,
    random_state 42; validation carved from train the same way) and compute the normalisation
    statistics of the train split for ``cfg``."""
    from ..data import align_classes, normalization_stats, split_indices
    x = np.ascontiguousarray(x, dtype=np.float32)
    y, names = align_classes(np.asarray(y, dtype=np.int64), list(class_names), cfg)
    seqs = np.asarray(sequences)
    if x.ndim != 4 or x.shape[1] != cfg.n_bands or tuple(x.shape[2:]) != tuple(cfg.input_size):
        raise BadInput(f"training data has shape {list(x.shape)}, the model takes [N, {cfg.n_bands}, "
                       f"{cfg.input_size[0]}, {cfg.input_size[1]}]")
    if not len(x) == len(y) == len(seqs):
        raise BadInput(f"training data: {len(x)} samples, {len(y)} labels, {len(seqs)} sequence ids")
    tr, te = split_indices(y, seqs, "train"), split_indices(y, seqs, "test")
    fit, val = _carve(y, seqs, tr)
    return Prepared(x=x, y=y, sequences=seqs, class_names=tuple(names), source=source, fit=fit,
                    val=val, test=te, stats=normalization_stats(x[tr], cfg), inputs=_inputs_of(cfg),
                    data=data)


def _carve(y, seqs, tr) -> tuple[np.ndarray, np.ndarray]:
    """``(fit, val)`` of the training side ``tr`` (:func:`drift_edge.data.carve_validation`), a
    side too small to carve a BadInput that says what to do."""
    from ..data import carve_validation
    try:
        return carve_validation(y, seqs, tr)
    except ValueError as e:
        raise BadInput(f"cannot carve a validation split from {len(np.unique(np.asarray(seqs)[tr]))} training "
                       f"sequences ({e}); use more data (--n-samples)") from None


def prepare(data: TrainData, cfg, *, with_test: bool = True) -> Prepared:
    """Load ``data`` for the model config ``cfg`` and split it. Synthetic data: the training side,
    the validation side (generated apart where the spec has one, else carved from the training
    side by sequence) and the whole held-out side of :func:`drift_edge.data.synthetic_split`
    (``with_test=False``: no held-out side generated, only recorded in the spec); captures:
    :func:`prepare_arrays` (80/20)."""
    from ..data import align_classes, load_dataset, normalization_stats, side_view, synthetic_split
    if data.source != "synthetic":
        x, y, seqs, names, source = load_dataset(data.source, cfg, seed=data.seed, n_total=data.n_samples)
        return prepare_arrays(x, y, seqs, names, cfg, source=source, data=data)
    sp = synthetic_split(cfg, n_train=data.n_samples, n_test=data.n_test, seed=data.seed, difficulty=data.difficulty,
                         train_only=not with_test, n_val=data.n_val)
    y, names = align_classes(np.asarray(sp.y, np.int64), list(sp.class_names), cfg)
    tr = sp.train_idx
    # a validation side of its own: the whole training side trains; else the carve
    fit, val = (tr, sp.val_idx) if len(sp.val_idx) else _carve(y, sp.sequences, tr)
    return Prepared(x=sp.x, y=y, sequences=sp.sequences, class_names=tuple(names), source=sp.source, fit=fit,
                    val=val, test=sp.test_idx, stats=normalization_stats(side_view(sp.x, tr), cfg),
                    inputs=_inputs_of(cfg), data=data, spec=sp.spec)
