"""Data: synthetic acquisition-model scenes, real captures, sequence-level splits and
normalisation statistics (see docs/interfaces.md, "Data")."""
from __future__ import annotations

import numpy as np
import torch

from ..bands import BandRatios
from ..errors import BadInput
from .captures import load_captures
from .splits import stratified_group_split
from .synthetic import Difficulty, generate

TEST_SIZE = 0.2
SPLIT_RANDOM_STATE = 42
# default synthetic dataset size (train + test, before the split) per preset: small enough that
# `drift-edge train --preset tiny --arch all` takes minutes on two cores
DEFAULT_N_SAMPLES = {"tiny": 960, "edge": 480, "paper": 160}
# Sanity bounds of a synthetic dataset: beyond them a request is a typo or a hostile file
# (a checkpoint's train_info.n_samples), not a dataset to generate.
MAX_N_SAMPLES = 1_000_000
MAX_SYNTHETIC_BYTES = 8 << 30


def default_n_samples(cfg) -> int:
    return DEFAULT_N_SAMPLES.get(cfg.preset, 240)


def check_n_samples(n, cfg=None, *, what: str = "--n-samples") -> int:
    """``n`` when it is an integer in 1..MAX_N_SAMPLES whose synthetic dataset (for ``cfg``'s
    bands and input size, float32) stays under MAX_SYNTHETIC_BYTES; else BadInput."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_N_SAMPLES:
        raise BadInput(f"{what} must be an integer in 1..{MAX_N_SAMPLES}, got {n!r}")
    if cfg is not None:
        nbytes = int(n) * cfg.n_bands * cfg.input_size[0] * cfg.input_size[1] * 4
        if nbytes > MAX_SYNTHETIC_BYTES:
            raise BadInput(f"{what} {n}: {n} synthetic samples of {cfg.n_bands}x{cfg.input_size[0]}x"
                           f"{cfg.input_size[1]} would take {nbytes / 2**30:.0f} GiB (limit "
                           f"{MAX_SYNTHETIC_BYTES >> 30} GiB); ask for fewer samples")
    return int(n)


def load_dataset(data: str, cfg, *, seed: int = 42, n_total: int | None = None):
    """Whole dataset before the split: ``(X, y, sequences, class_names, source)``.

    For ``"synthetic"`` ``n_total`` is the number of generated samples (default per preset)
    and ``seed`` the generator seed; for a path it is ignored."""
    if data == "synthetic":
        n = check_n_samples(n_total, cfg) if n_total is not None else default_n_samples(cfg)
        x, y, seqs, names, extras = generate(cfg.sensor, n, cfg.input_size, seed=seed)
        return x, y, seqs, names, f"synthetic:{extras['scenario']}(n={n},seed={seed})"
    x, y, seqs, names = load_captures(data, cfg)
    return x, y, seqs, names, str(data)


def _align_classes(y, names, cfg):
    """Re-index labels to the model's class order when the data's classes are among them."""
    if list(names) == list(cfg.class_names) or not set(names) <= set(cfg.class_names):
        return y, list(names)
    lut = np.array([cfg.class_names.index(n) for n in names], np.int64)
    return lut[y], list(cfg.class_names)


def split_indices(y, sequences, split: str, test_size: float = TEST_SIZE,
                  random_state: int = SPLIT_RANDOM_STATE) -> np.ndarray:
    if split not in ("train", "test"):
        raise BadInput(f"split must be 'train' or 'test', got {split!r}")
    tr, te = stratified_group_split(y, sequences, test_size=test_size, random_state=random_state)
    return tr if split == "train" else te


def load_split(data: str, cfg, split: str, *, seed: int = 42, n_samples: int | None = None):
    """``(X [N, B, H, W] float32 reflectance-scaled, y int64 [N], info)`` of one side of the
    sequence-level, stratified 80/20 split (random_state 42).

    ``n_samples``: for ``"synthetic"``, the size of the generated dataset *before* the split
    (default per preset, ``DEFAULT_N_SAMPLES``); for captures, at most this many samples of
    the split (a deterministic subset drawn with ``seed``). ``info`` holds ``class_names``,
    ``sequences`` (per sample), ``source``, ``n_total``."""
    if n_samples is not None:
        check_n_samples(n_samples, what="n_samples")
    synthetic = data == "synthetic"
    x, y, seqs, names, source = load_dataset(data, cfg, seed=seed, n_total=n_samples if synthetic else None)
    y, names = _align_classes(y, names, cfg)
    idx = split_indices(y, seqs, split)
    if not synthetic and n_samples is not None and n_samples < idx.size:
        idx = np.sort(np.random.default_rng(seed).choice(idx, n_samples, replace=False))
    info = {"class_names": names, "sequences": seqs[idx], "source": source, "split": split,
            "n_total": int(len(y))}
    return np.ascontiguousarray(x[idx]), y[idx], info


@torch.no_grad()
def normalization_stats(X: np.ndarray, cfg, chunk: int = 64) -> dict:
    """Per-band and per-ratio mean/std of a training split, as the model computes its ratios
    (same pairs, eps and clamp). Std is floored at 1e-6."""
    if len(X) == 0:
        raise BadInput("normalisation statistics need at least one sample")
    ratios = BandRatios(cfg.ratio_pairs, cfg.eps, cfg.ratio_clamp)
    k, b = len(cfg.ratio_pairs), X.shape[1]
    s = {"b1": torch.zeros(b, dtype=torch.float64), "b2": torch.zeros(b, dtype=torch.float64),
         "r1": torch.zeros(k, dtype=torch.float64), "r2": torch.zeros(k, dtype=torch.float64)}
    count = 0
    for i in range(0, len(X), chunk):
        xb = torch.from_numpy(np.ascontiguousarray(X[i:i + chunk])).double()
        rb = ratios(xb)
        s["b1"] += xb.sum((0, 2, 3)); s["b2"] += (xb ** 2).sum((0, 2, 3))   # noqa: E702
        s["r1"] += rb.sum((0, 2, 3)); s["r2"] += (rb ** 2).sum((0, 2, 3))   # noqa: E702
        count += xb.shape[0] * xb.shape[2] * xb.shape[3]

    def ms(a, a2):
        mean = a / count
        std = torch.sqrt(torch.clamp(a2 / count - mean ** 2, min=0.0)).clamp(min=1e-6)
        return [float(v) for v in mean], [float(v) for v in std]

    bm, bs = ms(s["b1"], s["b2"])
    rm, rs = ms(s["r1"], s["r2"])
    return {"band_mean": bm, "band_std": bs, "ratio_mean": rm, "ratio_std": rs}


__all__ = ["DEFAULT_N_SAMPLES", "MAX_N_SAMPLES", "Difficulty", "check_n_samples", "default_n_samples", "generate",
           "load_captures", "load_dataset", "load_split", "normalization_stats", "split_indices",
           "stratified_group_split"]
