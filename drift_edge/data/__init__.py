"""Data: synthetic acquisition-model scenes, real captures, sequence-level splits and
normalisation statistics (see docs/interfaces.md, "Data")."""
from __future__ import annotations

import json

import numpy as np
import torch

from ..bands import BandRatios
from ..errors import BadInput
from .captures import load_captures
from .splits import stratified_group_split
from .synthetic import (GENERATOR_VERSION, Difficulty, difficulty_record, generate, regenerate, resolve_difficulty,
                        side_view)

TEST_SIZE = 0.2
SPLIT_RANDOM_STATE = 42
#: default synthetic sizes per preset: (training side, held-out side), generated apart from
#: disjoint sessions. The held-out side is far larger than 80/20 would give, so that accuracy
#: retention can resolve a fraction of a point (docs/models-and-training.md, "Data and training"); multiples of 24 keep
#: the classes balanced on the hard scenes. The edge held-out side (2016 x 6 x 128 x 128 float32,
#: 793 MB) is generated chunk by chunk into a file-backed array (``backing.allocate``).
DEFAULT_SPLIT_SIZES = {"tiny": (768, 2016), "edge": (384, 2016), "paper": (160, 96)}
#: a validation side generated apart from the training side (disjoint sessions, as the held-out
#: side is), per preset; elsewhere validation is carved from the training side by sequence (80/20).
#: Edge: 96 carved samples left early stopping at the mercy of one lucky epoch (1.04 pts a sample;
#: edge DRIFT kept its epoch-8 best of 81.2 % and ended 10 pts under raw-only on the held-out
#: side); 288 samples (two chunks of whole sessions) cut the standard error from ~4.1 to ~2.4 pts
#: at 80 % and cost a forward pass each epoch (edge DRIFT eager, one core: ~55 ms a sample, 16 s).
#: The training side shrank 480 -> 384 so the samples trained on per epoch stay as many as before.
DEFAULT_VAL_SIZES = {"edge": 288}
# Sanity bounds of a synthetic dataset: beyond them a request is a typo or a hostile file
# (a checkpoint's train_info), not a dataset to generate.
MAX_N_SAMPLES = 1_000_000
MAX_SYNTHETIC_BYTES = 8 << 30


DIFFICULTY_NAMES = ("hard", "easy")


def default_split_sizes(cfg) -> tuple[int, int]:
    return DEFAULT_SPLIT_SIZES.get(cfg.preset, (240, 240))


def default_val_size(cfg) -> int:
    """Samples of the preset's own validation side (0: validation is carved from training)."""
    return DEFAULT_VAL_SIZES.get(cfg.preset, 0)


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


_CACHE: dict[str, object] = {}


def check_n_val(n, cfg=None) -> int:
    """``n`` when it is 0 (validation carved from the training side) or a valid sample count."""
    if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n == 0:
        return 0
    return check_n_samples(n, cfg, what="n_val (--n-val)")


def synthetic_spec(cfg, *, n_train: int | None = None, n_test: int | None = None, seed: int = 42,
                   difficulty=None, n_val: int | None = None) -> dict:
    """The spec (``train_info["data_spec"]``) of the synthetic split :func:`synthetic_split` would
    generate for these settings, without generating it (sizes default per preset; ``n_val`` 0:
    no validation side, the spec then has no ``n_val`` key)."""
    dn_train, dn_test = default_split_sizes(cfg)
    n_train = check_n_samples(n_train, cfg, what="n_train") if n_train is not None else dn_train
    n_test = check_n_samples(n_test, cfg, what="n_test") if n_test is not None else dn_test
    n_val = check_n_val(n_val, cfg) if n_val is not None else default_val_size(cfg)
    spec = {"kind": "synthetic-split", "generator_version": GENERATOR_VERSION, "sensor": cfg.sensor,
            "n_train": int(n_train), "n_test": int(n_test), "size": [int(v) for v in cfg.input_size],
            "seed": int(seed), "difficulty": difficulty_record(resolve_difficulty(difficulty))}
    if n_val:
        spec["n_val"] = int(n_val)
    return spec


def synthetic_split(cfg, *, n_train: int | None = None, n_test: int | None = None, seed: int = 42,
                    difficulty=None, spec: dict | None = None, train_only: bool = False, n_val: int | None = None):
    """The synthetic train, validation (when the spec has one) and held-out sides for ``cfg``
    (:func:`synthetic.generate_split`), or exactly the data a ``spec`` (a checkpoint's
    ``train_info["data_spec"]``) describes. The last split is cached, so export, robustness and
    evaluate in one process generate it once. ``train_only``: the training and validation sides
    alone (``test_idx`` empty; the spec still names the held-out side, which changes neither)."""
    if spec is None:
        spec = synthetic_spec(cfg, n_train=n_train, n_test=n_test, seed=seed, difficulty=difficulty, n_val=n_val)
    check_spec(spec, cfg)
    key = json.dumps(spec, sort_keys=True)
    if key in _CACHE:
        return _CACHE[key]
    if train_only:
        return regenerate(spec, train_only=True)
    _CACHE.clear()   # one dataset at a time: bounded memory
    _CACHE[key] = regenerate(spec)
    return _CACHE[key]


def check_spec(spec, cfg=None) -> dict:
    """A synthetic split spec with sane types and sizes (it may come from a checkpoint header)."""
    if not isinstance(spec, dict) or spec.get("kind") != "synthetic-split":
        raise BadInput(f"data spec must be a synthetic-split object, got {spec!r:.80}")
    for k in ("n_train", "n_test", "seed", "n_val"):
        v = spec.get(k)
        if k == "n_val" and "n_val" not in spec:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or not (0 <= v < 2 ** 32 if k == "seed" else 1 <= v):
            raise BadInput(f"data spec {k} must be a {'seed' if k == 'seed' else 'positive integer'}, got {v!r}")
    check_n_samples(spec["n_train"] + spec["n_test"] + spec.get("n_val", 0), cfg,
                    what="data spec n_train + n_val + n_test")
    size = spec.get("size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and 1 <= v <= 4096 for v in size)):
        raise BadInput(f"data spec size must be [H, W], got {size!r}")
    if cfg is not None and (spec.get("sensor") != cfg.sensor or tuple(size) != tuple(cfg.input_size)):
        raise BadInput(f"data spec is for {spec.get('sensor')} at {size}, the model takes {cfg.sensor} at "
                       f"{list(cfg.input_size)}")
    if not isinstance(spec.get("difficulty"), (str, dict)):
        raise BadInput(f"data spec difficulty must be a name or an object, got {spec.get('difficulty')!r}")
    return spec


def load_dataset(data: str, cfg, *, seed: int = 42, n_total: int | None = None, difficulty=None):
    """Whole dataset, for the 80/20 sequence split: ``(X, y, sequences, class_names, source)``.

    For ``"synthetic"`` ``n_total`` generated samples (default: both default sides together) with
    the generator seed ``seed`` and ``difficulty`` (default hard); for a path it is ignored."""
    if data == "synthetic":
        n = check_n_samples(n_total, cfg) if n_total is not None else sum(default_split_sizes(cfg))
        x, y, seqs, names, extras = generate(cfg.sensor, n, cfg.input_size, seed=seed, difficulty=difficulty)
        d = extras["difficulty"] if isinstance(extras["difficulty"], str) else "custom"
        return x, y, seqs, names, f"synthetic:{extras['scenario']}(n={n},seed={seed},difficulty={d})"
    x, y, seqs, names = load_captures(data, cfg)
    return x, y, seqs, names, str(data)


def align_classes(y, names, cfg):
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


def carve_validation(y, sequences, train_idx) -> tuple[np.ndarray, np.ndarray]:
    """``(fit, val)``: the validation split carved from the training side ``train_idx`` where
    there is no validation side of its own (the sequence-level, stratified 20 %, random_state 42)
    and the rest, which trains. The one definition training and the export's accuracy control
    share; BadInput when the side has too few sequences to carve."""
    train_idx = np.asarray(train_idx)
    fit, val = stratified_group_split(np.asarray(y)[train_idx], np.asarray(sequences)[train_idx],
                                      test_size=TEST_SIZE, random_state=SPLIT_RANDOM_STATE)
    return train_idx[fit], train_idx[val]


def _sequence_split(y, sequences, split: str) -> np.ndarray:
    """One side of the sequence-level 80/20 split of a whole dataset (captures, legacy synthetic),
    ``"val"`` carved from its training side."""
    tr, te = stratified_group_split(y, sequences, test_size=TEST_SIZE, random_state=SPLIT_RANDOM_STATE)
    if split == "test":
        return te
    return tr if split == "train" else carve_validation(y, sequences, tr)[1]


def load_split(data: str, cfg, split: str, *, seed: int = 42, n_samples: int | None = None,
               n_test: int | None = None, difficulty=None, spec: dict | None = None):
    """``(X [N, B, H, W] float32 reflectance-scaled, y int64 [N], info)`` of one side:
    ``"train"``, ``"val"`` or ``"test"``.

    Synthetic data: the train, validation or held-out side of :func:`synthetic_split`
    (``n_samples`` the training side, ``n_test`` the held-out side, default per preset; or exactly
    ``spec``); ``"val"`` is the validation side where the spec has one, else the split training
    carves from the training side by sequence (:func:`carve_validation`), and ``"train"`` is the whole
    training side either way.
    Captures: the sequence-level, stratified 80/20 split (random_state 42), ``n_samples`` at most
    this many samples of the side (a deterministic subset drawn with ``seed``). ``info`` holds
    ``class_names``, ``sequences`` (per sample), ``source``, ``n_total`` and, for synthetic data,
    the ``spec`` that regenerates it."""
    if split not in ("train", "val", "test"):
        raise BadInput(f"split must be 'train', 'val' or 'test', got {split!r}")
    if n_samples is not None:
        check_n_samples(n_samples, what="n_samples")
    if data == "synthetic":
        sp = synthetic_split(cfg, n_train=n_samples, n_test=n_test, seed=seed, difficulty=difficulty, spec=spec)
        y, names = align_classes(sp.y, sp.class_names, cfg)
        if split != "val":
            idx = sp.train_idx if split == "train" else sp.test_idx
        else:
            idx = sp.val_idx if len(sp.val_idx) else carve_validation(y, sp.sequences, sp.train_idx)[1]
        info = {"class_names": names, "sequences": sp.sequences[idx], "source": sp.source, "split": split,
                "n_total": int(len(sp.y)), "spec": sp.spec}
        return side_view(sp.x, idx), y[idx], info      # a view: the sides are contiguous ranges
    x, y, seqs, names, source = load_dataset(data, cfg, seed=seed)
    y, names = align_classes(y, names, cfg)
    idx = _sequence_split(y, seqs, split)
    if n_samples is not None and n_samples < idx.size:
        idx = np.sort(np.random.default_rng(seed).choice(idx, n_samples, replace=False))
    info = {"class_names": names, "sequences": seqs[idx], "source": source, "split": split,
            "n_total": int(len(y))}
    return np.ascontiguousarray(x[idx]), y[idx], info


def checkpoint_split(data: str, cfg, split: str, train_info: dict | None):
    """The ``split`` side of the very dataset a checkpoint was trained on (its ``train_info``):
    its synthetic ``data_spec``; a legacy checkpoint's easy 80/20 synthetic dataset of
    ``n_samples`` (seed ``data_seed``); the preset's default split for untrained weights; or, for a
    captures path, that path's split."""
    ti = train_info or {}
    if data != "synthetic":
        return load_split(data, cfg, split)
    if isinstance(ti.get("data_spec"), dict):
        return load_split(data, cfg, split, spec=ti["data_spec"])
    if ti.get("data") == "synthetic" and ti.get("n_samples"):   # trained before the hard scenes (v1)
        n = check_n_samples(int(ti["n_samples"]), cfg, what="train_info.n_samples")
        seed = int(ti.get("data_seed", 42))
        x, y, seqs, names, source = load_dataset(data, cfg, seed=seed, n_total=n, difficulty="easy")
        y, names = align_classes(y, names, cfg)
        idx = _sequence_split(y, seqs, split)
        return (np.ascontiguousarray(x[idx]), y[idx],
                {"class_names": names, "sequences": seqs[idx], "source": source, "split": split, "n_total": n})
    return load_split(data, cfg, split)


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


__all__ = ["DEFAULT_SPLIT_SIZES", "DEFAULT_VAL_SIZES", "MAX_N_SAMPLES", "Difficulty", "carve_validation",
           "check_n_samples", "check_n_val", "check_spec", "checkpoint_split", "default_val_size", "default_split_sizes", "generate", "load_captures", "load_dataset", "load_split",
           "normalization_stats", "side_view", "split_indices", "stratified_group_split", "synthetic_spec",
           "synthetic_split"]
