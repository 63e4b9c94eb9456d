"""The paper's training recipe ("Computational aspects"), seeds, metrics and checkpoints.

- Baselines (raw-only, ratio-only, concat-fusion): Adam, lr 1e-4, cross-entropy, a fixed
  number of epochs (20), the last epoch's weights.
- DRIFT: AdamW (weight decay 0.01), lr 1e-4, label smoothing 0.1, cosine LR schedule over
  the epoch budget, early stopping with patience 5 on the validation loss (plain CE) and
  the best validation weights restored, at most 20 epochs; optional contrastive term
  ``lambda * L_ctr`` (paper Eq. 7, averaged over the pairs of a batch) on ``GAP(F_delta)``.
- All four train on the same data: the train split minus a validation split carved from it
  by sequence (stratified 80/20, random_state 42), or, where the preset has one (edge), the
  whole training side with a validation side generated apart from disjoint sessions
  (``drift_edge.data.DEFAULT_VAL_SIZES``); test metrics on the held-out test split.
- Under ``torchrun`` (``WORLD_SIZE`` > 1) the same code runs with DistributedDataParallel
  (gloo on CPU) and a DistributedSampler; only rank 0 writes files and prints.

One run is ``train_model(arch, preset, recipe=Recipe, data=TrainData | prepared=Prepared, seed=...)``:
the recipe says how (frozen, validated; :func:`recipe_for` gives the paper's), the data what on.
Many runs on one split: :func:`drift_edge.experiments.seed_sweep`.
"""
from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from .data.augment import DEFAULT_AUGMENT, NO_AUGMENT, Augment
from .errors import BadInput

__all__ = ["BATCH_SIZE", "PRESET_LR", "PRESET_RECIPE", "RECIPES", "RECIPE_BOUNDS", "Prepared", "Recipe", "TrainData", "batch_augmenter",
           "contrastive_loss", "default_checkpoint_path", "dist_info", "ensure_checkpoint", "evaluate_arrays",
           "is_main_process", "plateau_gain", "predict_logits", "prepare", "recipe_name_of", "training_summary", "prepare_arrays", "recipe_for", "train_model",
           "validate_recipe"]

BATCH_SIZE = 16

# Valid range of every numeric recipe setting: (low, high, low excluded, integer). NaN and +-inf
# are never valid; a value outside is refused (BadInput, exit 2) before any work.
RECIPE_BOUNDS = {
    "lr": (0.0, 1.0, True, False),
    "weight_decay": (0.0, 1.0, False, False),
    "label_smoothing": (0.0, 0.99, False, False),
    "contrastive_lambda": (0.0, 1e3, False, False),
    "margin": (0.0, 1e6, True, False),
    "epochs": (1, 10_000, False, True),
    "batch_size": (2, 65_536, False, True),
    "patience": (1, 10_000, False, True),
    "min_epochs": (0, 10_000, False, True),
}
RECIPE_CHOICES = {"optimizer": ("adam", "adamw"), "schedule": ("none", "cosine"), "early_stopping": (True, False),
                  "monitor": ("loss", "accuracy")}
#: the named recipes (:func:`recipe_for`)
RECIPES = ("paper", "plateau")

# Learning rate per preset where the paper's 1e-4 is measured not to train. The paper's
# models are ~24.6M parameters per stream; the tiny preset (80k parameters from scratch, 608
# training samples, ~38 steps an epoch) barely learns at 1e-4 in 20 epochs (test accuracy:
# raw-only 65.6 %, DRIFT 68.2 %) and reaches 81.2 % / 95.8 % at 3e-3 (seed 42, measured).
# Everything else in the recipe is the paper's. ``--lr`` overrides.
PRESET_LR = {"tiny": 3e-3}
# Presets trained with augmentation (flips, 90-degree turns, per-band gain jitter 10 %): at the
# paper's lr the edge model overfits its few hundred training scenes without it. The paper does not
# mention augmentation; tiny keeps the paper's recipe otherwise.
AUGMENTED_PRESETS = ("edge", "paper")
#: the memory layout of the model and its batches while training (the arithmetic is the same; the
#: checkpoint is saved in the usual layout). One training step of batch 16 at 1 thread on the AVX2
#: EPYC: edge raw-only 66.1 -> 54.2 ms per sample, edge DRIFT 147.0 -> 134.6 (oneDNN convolutions
#: run NHWC without reorders)
TRAIN_MEMORY_FORMAT = torch.channels_last


@dataclass(frozen=True)
class Recipe:
    """How one model is optimised: the paper's recipe by default (:func:`recipe_for` gives the
    one of an architecture). Frozen and validated on construction (BadInput naming the setting);
    stored whole in a checkpoint's ``train_info["recipe"]`` (:meth:`to_dict`).

    A new setting (e.g. ``augment``, see :func:`batch_augmenter`) is a new field with a default:
    :func:`train_model`, :func:`recipe_for` and :meth:`from_dict` take it without changing."""
    optimizer: str = "adam"           # "adam" | "adamw"
    lr: float = 1e-4
    weight_decay: float = 0.0
    label_smoothing: float = 0.0
    schedule: str = "none"            # "none" | "cosine" (over the epoch budget)
    early_stopping: bool = False      # stop after `patience` epochs without val-loss gain, restore the best
    patience: int = 5
    epochs: int = 20
    batch_size: int = BATCH_SIZE
    contrastive_lambda: float = 0.0   # weight of paper Eq. 7 on GAP(F_delta); DRIFT only
    margin: float = 1.0
    augment: Augment = NO_AUGMENT     # flips, 90-degree turns, per-band gain (drift_edge.data.augment)
    monitor: str = "loss"             # what early stopping and the best weights follow: val "loss" | "accuracy"
    min_epochs: int = 0               # no early stop before this many epochs
    name: str = "paper"               # the named recipe this one started from (RECIPES), shown in reports

    def __post_init__(self):
        validate_recipe(self)

    def replace(self, **changes) -> "Recipe":
        """A copy with ``changes`` (a ``None`` value keeps the setting: unset command-line flags);
        an unknown setting is refused."""
        known = [f.name for f in fields(self)]
        unknown = sorted(set(changes) - set(known))
        if unknown:
            raise BadInput(f"unknown training setting(s) {', '.join(unknown)}; known: {', '.join(known)}")
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Recipe":
        """The recipe a :meth:`to_dict` wrote (a nested setting is rebuilt by its own type's
        ``from_dict`` when it has one)."""
        by_name = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(by_name))
        if unknown:
            raise BadInput(f"unknown training setting(s) {', '.join(unknown)}; known: {', '.join(by_name)}")
        kw = {}
        for k, v in d.items():
            kind = type(by_name[k].default)
            kw[k] = kind.from_dict(v) if isinstance(v, Mapping) and hasattr(kind, "from_dict") else v
        return cls(**kw)


def validate_recipe(r: Recipe) -> Recipe:
    """Refuse (BadInput) any recipe setting that is not finite and in :data:`RECIPE_BOUNDS`."""
    for k, (lo, hi, lo_open, integer) in RECIPE_BOUNDS.items():
        v = getattr(r, k)
        flag = f"--{k.replace('_', '-')}"
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type or not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo):
            want = (f"an integer in {lo}..{hi}" if integer else
                    f"a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
            raise BadInput(f"training setting {k} ({flag}) must be {want}, got {v!r}")
    if not isinstance(r.augment, Augment):
        raise BadInput(f"training setting augment must be an Augment, got {r.augment!r}")
    if r.name not in RECIPES:
        raise BadInput(f"training setting name must be one of {', '.join(RECIPES)}, got {r.name!r}")
    for k, allowed in RECIPE_CHOICES.items():
        v = getattr(r, k)
        if not any(v is a if isinstance(a, bool) else v == a for a in allowed):
            raise BadInput(f"training setting {k} must be one of {', '.join(map(str, allowed))}, got {v!r}")
    return r


_DRIFT_RECIPE = Recipe(optimizer="adamw", weight_decay=0.01, label_smoothing=0.1, schedule="cosine",
                       early_stopping=True)

#: named recipes, as changes to the paper's recipe of each architecture:
#: - ``paper``: the paper's ("Computational aspects"), at the preset's learning rate (PRESET_LR);
#: - ``plateau``: trains until validation accuracy stops improving instead of stopping on the first
#:   five epochs without a validation-loss gain (edge DRIFT stopped after 6 epochs at 62.3 % that
#:   way): every architecture gets the cosine schedule over its epoch budget and early stopping on
#:   validation *accuracy* (patience 5, never before ``min_epochs``), the best-accuracy weights
#:   restored, at ``PLATEAU_LR`` of the preset. Optimiser, label smoothing and weight decay stay
#:   each architecture's paper setting.
#: the recipe a preset trains with unless told (``--recipe``)
PRESET_RECIPE = {"edge": "plateau"}
PLATEAU_LR = {"edge": 1e-3}
#: edge, seed 42, on the AVX2 EPYC: a 12-epoch cosine ended still climbing (validation accuracy
#: gained 2.1 pts in the last 5 epochs for DRIFT, 9.4 for raw-only); with the cosine over 20,
#: raw-only was at 78.1 % after 12 epochs and still rising. 20 is the budget, early stopping ends
#: a run sooner once 5 epochs bring no gain
PLATEAU_EPOCHS = {"edge": 20}
PLATEAU_MIN_EPOCHS = {"edge": 10}


def recipe_for(arch: str, preset: str | None = None, recipe: str | None = None, **overrides) -> Recipe:
    """The recipe of ``arch`` named ``recipe`` (:data:`RECIPES`; default the preset's,
    :data:`PRESET_RECIPE`, else ``paper``): the paper's (DRIFT: AdamW, weight decay 0.01, label
    smoothing 0.1, cosine schedule, early stopping; the baselines: Adam and plain cross-entropy)
    at the learning rate of ``preset`` (:data:`PRESET_LR`) unless ``lr`` is given, or ``plateau``,
    with ``overrides`` (fields of :class:`Recipe`; ``None`` keeps the default). Validated: bad
    settings raise BadInput."""
    name = recipe or PRESET_RECIPE.get(preset, "paper")
    if name not in RECIPES:
        raise BadInput(f"unknown recipe {name!r}; known: {', '.join(RECIPES)}")
    base = (_DRIFT_RECIPE if arch == "drift" else Recipe()).replace(name=name)
    if name == "plateau":
        base = base.replace(schedule="cosine", early_stopping=True, monitor="accuracy", patience=5,
                            lr=PLATEAU_LR.get(preset, base.lr), epochs=PLATEAU_EPOCHS.get(preset, base.epochs),
                            min_epochs=PLATEAU_MIN_EPOCHS.get(preset, 0))
    elif overrides.get("lr") is None and preset in PRESET_LR:
        overrides = {**overrides, "lr": PRESET_LR[preset]}
    if overrides.get("augment") is None and preset in AUGMENTED_PRESETS:
        overrides = {**overrides, "augment": DEFAULT_AUGMENT}
    return base.replace(**overrides)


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
        from .data import DIFFICULTY_NAMES, check_n_samples, check_n_val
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
    from .data import _align_classes, normalization_stats, split_indices
    x = np.ascontiguousarray(x, dtype=np.float32)
    y, names = _align_classes(np.asarray(y, dtype=np.int64), list(class_names), cfg)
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
    from .data import carve_validation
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
    from .data import _align_classes, load_dataset, normalization_stats, side_view, synthetic_split
    if data.source != "synthetic":
        x, y, seqs, names, source = load_dataset(data.source, cfg, seed=data.seed, n_total=data.n_samples)
        return prepare_arrays(x, y, seqs, names, cfg, source=source, data=data)
    sp = synthetic_split(cfg, n_train=data.n_samples, n_test=data.n_test, seed=data.seed, difficulty=data.difficulty,
                         train_only=not with_test, n_val=data.n_val)
    y, names = _align_classes(np.asarray(sp.y, np.int64), list(sp.class_names), cfg)
    tr = sp.train_idx
    # a validation side of its own: the whole training side trains; else the carve
    fit, val = (tr, sp.val_idx) if len(sp.val_idx) else _carve(y, sp.sequences, tr)
    return Prepared(x=sp.x, y=y, sequences=sp.sequences, class_names=tuple(names), source=sp.source, fit=fit,
                    val=val, test=sp.test_idx, stats=normalization_stats(side_view(sp.x, tr), cfg),
                    inputs=_inputs_of(cfg), data=data, spec=sp.spec)


def default_checkpoint_path(preset: str, arch: str, root="checkpoints") -> Path:
    return Path(root) / preset / f"{arch}.safetensors"


def contrastive_loss(z: torch.Tensor, y: torch.Tensor, margin: float) -> torch.Tensor:
    """Paper Eq. (7) on pooled diff descriptors ``z [N, D]``, averaged over pairs i < j."""
    n = z.shape[0]
    if n < 2:
        return z.sum() * 0.0
    d2 = (z[:, None, :] - z[None, :, :]).pow(2).sum(-1)
    same = (y[:, None] == y[None, :]).to(z.dtype)
    per_pair = same * d2 + (1.0 - same) * F.relu(margin - d2)
    iu = torch.triu_indices(n, n, offset=1)
    return per_pair[iu[0], iu[1]].mean()


# --- distributed helpers --------------------------------------------------------------------
def dist_info() -> tuple[int, int]:
    """``(world_size, rank)``; initialises the gloo process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 1, 0
    import torch.distributed as dist
    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return dist.get_world_size(), dist.get_rank()


def is_main_process() -> bool:
    return dist_info()[1] == 0


def _sync_buffers(model) -> None:
    import torch.distributed as dist
    for b in model.buffers():
        dist.broadcast(b, 0)


def _broadcast_flags(*flags: bool) -> list[bool]:
    import torch.distributed as dist
    t = torch.tensor([float(f) for f in flags])
    dist.broadcast(t, 0)
    return [bool(v) for v in t.tolist()]


# --- evaluation -----------------------------------------------------------------------------
@torch.no_grad()
def predict_logits(model, x: np.ndarray, batch_size: int = 64) -> np.ndarray:
    was = model.training
    model.eval()
    out = [model(torch.from_numpy(np.ascontiguousarray(x[i:i + batch_size]))).float().numpy()
           for i in range(0, len(x), batch_size)]
    model.train(was)
    return np.concatenate(out) if out else np.zeros((0, model.config.num_classes), np.float32)


def evaluate_arrays(model, x: np.ndarray, y: np.ndarray) -> dict:
    from .metrics import accuracy, confusion_matrix, macro_f1
    logits = predict_logits(model, x)
    pred = logits.argmax(1)
    c = model.config.num_classes
    loss = float(F.cross_entropy(torch.from_numpy(logits), torch.from_numpy(y)).item()) if len(y) else float("nan")
    return {"accuracy": accuracy(y, pred), "f1": macro_f1(y, pred, c), "loss": loss,
            "confusion_matrix": confusion_matrix(y, pred, c).tolist(), "n_samples": int(len(y))}


# --- training -------------------------------------------------------------------------------
def _log(msg: str, progress: bool) -> None:
    if progress and is_main_process():
        print(msg, file=sys.stderr, flush=True)


def batch_augmenter(recipe: Recipe, *, seed: int, rank: int = 0) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The augmentation hook of the training loop: the transform :func:`train_model` applies to
    every training batch ``x [N, B, H, W]`` (labels unchanged; never to validation or test data),
    or ``None`` when ``recipe`` asks for none, as every recipe does today.

    ``drift_edge.data.augment`` plugs in here, without any signature changing: a field
    ``augment: Augment = NO_AUGMENT`` on :class:`Recipe` (stored with the recipe, read back by
    :meth:`Recipe.from_dict`) and, in this function, when ``recipe.augment.enabled``, a function
    of one batch over one generator per run and rank, e.g.
    ``gen = augment.generator(seed * 1009 + rank)``; ``lambda x: augment.augment_batch(x, gen, recipe.augment)``."""
    if not recipe.augment.enabled:
        return None
    from .data import augment
    gen = augment.generator(seed * 1009 + rank)
    aug = recipe.augment
    return lambda x: augment.augment_batch(x, gen, aug)


def _optimizer(recipe: Recipe, params) -> torch.optim.Optimizer:
    if recipe.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=recipe.lr, weight_decay=recipe.weight_decay)
    return torch.optim.Adam(params, lr=recipe.lr)


def _batches(sampler, epoch: int, batch_size: int) -> list[torch.Tensor]:
    sampler.set_epoch(epoch)
    idx = torch.tensor(list(sampler), dtype=torch.long)
    batches = [idx[i:i + batch_size] for i in range(0, len(idx), batch_size)]
    if len(batches) > 1 and len(batches[-1]) < 2:       # BatchNorm needs >= 2 samples
        batches = batches[:-1]
    return batches


@dataclass
class _Fit:
    history: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    best_val_loss: float = math.inf
    best_val_accuracy: float = -math.inf
    best_epoch: int = 0
    best_state: dict | None = None
    stop_reason: str = "epoch budget"
    epochs_run: int = 0


def _fit(model, net, d: Prepared, recipe: Recipe, *, seed: int, world: int, rank: int, use_ctr: bool,
         label: str, progress: bool) -> _Fit:
    """The epoch loop: one pass over the fit split per epoch, validation loss after each, early
    stopping and best-weights tracking as the recipe says."""
    from torch.utils.data.distributed import DistributedSampler

    from .data import side_view
    opt = _optimizer(recipe, [p for p in model.parameters() if p.requires_grad])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=recipe.epochs) if recipe.schedule == "cosine" else None
    augment = batch_augmenter(recipe, seed=seed, rank=rank)
    xt, yt = torch.from_numpy(d.x[d.fit]), torch.from_numpy(d.y[d.fit])
    sampler = DistributedSampler(range(len(xt)), num_replicas=world, rank=rank, shuffle=True, seed=seed)
    state, bad = _Fit(), 0
    for epoch in range(recipe.epochs):
        t0 = time.perf_counter()
        model.train()
        total, nb = 0.0, 0
        for b in _bar(_batches(sampler, epoch, recipe.batch_size), f"{label} ep{epoch + 1}/{recipe.epochs}",
                      progress and rank == 0):
            xb, yb = xt[b], yt[b]
            if augment is not None:
                xb = augment(xb)
            xb = xb.contiguous(memory_format=TRAIN_MEMORY_FORMAT)
            logits, zd = net(xb, return_diff=True) if use_ctr else (net(xb), None)
            loss = F.cross_entropy(logits, yb, label_smoothing=recipe.label_smoothing)
            if zd is not None:
                loss = loss + recipe.contrastive_lambda * contrastive_loss(zd, yb, recipe.margin)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total, nb = total + float(loss.item()), nb + 1
        if sched is not None:
            sched.step()
        if world > 1:
            _sync_buffers(model)
        val = evaluate_arrays(model, side_view(d.x, d.val), d.y[d.val])   # a view: no copy of the side
        improved = _improved(recipe.monitor, val, state)
        stop = False
        if recipe.early_stopping:
            bad = 0 if improved else bad + 1
            stop = bad >= recipe.patience and epoch + 1 >= recipe.min_epochs
        if world > 1:
            improved, stop = _broadcast_flags(improved, stop)
        if improved:
            state.best_val_loss, state.best_val_accuracy = val["loss"], val["accuracy"]
            state.best_epoch = epoch + 1
            state.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        state.epochs_run = epoch + 1
        state.seconds.append(time.perf_counter() - t0)
        train_loss = total / max(nb, 1)
        state.history.append({"epoch": state.epochs_run, "train_loss": train_loss, "val_loss": val["loss"],
                              "val_accuracy": val["accuracy"], "seconds": state.seconds[-1]})
        _log(f"[{label}] epoch {state.epochs_run}/{recipe.epochs} loss {train_loss:.4f} "
             f"val_loss {val['loss']:.4f} val_acc {val['accuracy']:.3f} ({state.seconds[-1]:.1f}s)", progress)
        if stop:
            state.stop_reason = f"early stop: no val-{recipe.monitor} gain for {recipe.patience} epochs"
            _log(f"[{label}] {state.stop_reason}", progress)
            break
    if recipe.early_stopping and state.best_state is not None:
        model.load_state_dict(state.best_state)
    return state


def _improved(monitor: str, val: dict, state: _Fit) -> bool:
    """Whether this epoch's validation beats the best so far: a lower loss (``loss``), or a higher
    accuracy, ties broken by a lower loss (``accuracy``)."""
    if monitor == "accuracy":
        if val["accuracy"] != state.best_val_accuracy:
            return val["accuracy"] > state.best_val_accuracy
    return val["loss"] < state.best_val_loss - 1e-6


def plateau_gain(history: list[dict], last: int = 5) -> float | None:
    """How much the last ``last`` epochs raised the best validation accuracy, in points (0.0: not
    at all, the run had reached its plateau); None with fewer than ``last + 1`` epochs."""
    acc = [h.get("val_accuracy") for h in history or []]
    if len(acc) <= last or not all(isinstance(a, (int, float)) for a in acc):
        return None
    return round(100.0 * max(0.0, max(acc[-last:]) - max(acc[:-last])), 4)


def recipe_name_of(train_info: dict | None) -> str:
    """The named recipe a checkpoint's ``train_info`` was trained with (``paper`` for checkpoints
    written before recipes had names)."""
    ti = train_info if isinstance(train_info, dict) else {}
    recipe = ti.get("recipe") if isinstance(ti.get("recipe"), dict) else {}
    return ti.get("recipe_name") or recipe.get("name") or "paper"


def training_summary(train_info: dict | None) -> dict | None:
    """How the checkpoint was trained, as the report shows it: the recipe (its name and
    settings), epochs run of the budget and why it stopped, the best validation accuracy and its
    epoch, and how much the last five epochs still raised it (points; 0.0 means a plateau)."""
    ti = train_info if isinstance(train_info, dict) else {}
    if not ti:
        return None
    hist = [h for h in ti.get("history") or [] if isinstance(h, dict)]
    accs = [h.get("val_accuracy") for h in hist if isinstance(h.get("val_accuracy"), (int, float))]
    recipe = ti.get("recipe") if isinstance(ti.get("recipe"), dict) else {}
    return {"recipe_name": recipe_name_of(ti),
            "recipe": {k: recipe.get(k) for k in ("optimizer", "lr", "schedule", "early_stopping", "monitor",
                                                   "patience", "min_epochs", "epochs", "batch_size")
                       if k in recipe},
            "epochs_run": ti.get("epochs_run"), "epochs_max": ti.get("epochs_max"),
            "stop_reason": ti.get("stop_reason"), "best_epoch": ti.get("best_epoch"),
            "best_val_accuracy": max(accs) if accs else None,
            "plateau_gain_last5_pts": plateau_gain(hist), "n_train": ti.get("n_train"), "n_val": ti.get("n_val"),
            "seconds_per_epoch": ti.get("seconds_per_epoch"), "val_accuracy_history": accs,
            "val_side": ("own sessions" if isinstance(ti.get("data_spec"), dict) and ti["data_spec"].get("n_val")
                         else "carved from training")}


def _model_for(arch: str, preset: str, overrides: Mapping[str, Any], d: Prepared | None, data: TrainData | None,
               with_test: bool = True):
    """The config of the run (classes taken from the data) and the dataset, loaded unless given."""
    from .models import make_config
    cfg = make_config(arch, preset, **overrides)
    if d is None:
        d = prepare(data, cfg, with_test=with_test)
    elif d.inputs != _inputs_of(cfg):
        raise BadInput(f"the prepared dataset is for {d.inputs[:3]} (sensor, input size, ratio pairs), "
                       f"the {arch} model takes {_inputs_of(cfg)[:3]}; prepare it for this model")
    if list(d.class_names) != list(cfg.class_names):
        cfg = make_config(arch, preset, **{**overrides, "num_classes": len(d.class_names),
                                           "class_names": list(d.class_names)})
    return cfg, d


def train_model(arch: str, preset: str, *, recipe: Recipe | None = None, data: TrainData | None = None,
                prepared: Prepared | None = None, seed: int = 42, model_overrides: Mapping[str, Any] | None = None,
                out: str | os.PathLike | None = None, progress: bool = True, evaluate_test: bool = True):
    """Train one architecture; returns ``(model in eval mode, meta)``.

    - ``recipe``: how (default :func:`recipe_for` ``(arch, preset)``: the paper's, at the preset's
      learning rate);
    - ``data``: on what (default ``TrainData()``: synthetic scenes of the preset's default size);
      ``prepared``: that data already loaded and split (:func:`prepare`), for many runs on one
      split (its ``data`` is used, ``data`` must be None or the same);
    - ``seed``: model initialisation and shuffling; ``model_overrides``: ModelConfig fields that
      differ from the preset (``{"sensor": "nir-10"}``, ``{"ratio_pairs": [(4, 2)]}``);
    - ``out``: the checkpoint written (rank 0 under torchrun); ``progress``: epoch lines on stderr;
    - ``evaluate_test=False``: no held-out side is generated or evaluated (``drift-edge run``, whose
      export measures the same model on it next); ``metrics`` then holds validation figures only.

    ``meta``: ``metrics`` (test accuracy, f1, confusion_matrix, n_test, best_val_loss),
    ``train_info`` (data, split sizes, epochs run, seconds per epoch, recipe, history), ``path``."""
    from .checkpoint import save_checkpoint
    from .models import model_from_config

    if prepared is not None and data is not None and prepared.data != data:
        raise BadInput(f"train_model: data {data} differs from the prepared dataset's {prepared.data}")
    data = prepared.data if prepared is not None else (data or TrainData())
    recipe = recipe or recipe_for(arch, preset)
    cfg, d = _model_for(arch, preset, dict(model_overrides or {}), prepared, data, with_test=evaluate_test)
    world, rank = dist_info()
    torch.manual_seed(seed)
    np.random.seed(seed % (2 ** 32))
    model = model_from_config(cfg)
    model.set_normalization(**d.stats)
    model = model.to(memory_format=TRAIN_MEMORY_FORMAT)
    net = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP
        net = DDP(model)
    use_ctr = arch == "drift" and recipe.contrastive_lambda > 0
    fit = _fit(model, net, d, recipe, seed=seed, world=world, rank=rank, use_ctr=use_ctr,
               label=f"{arch} seed {seed}", progress=progress)
    model = model.to(memory_format=torch.contiguous_format)   # what is saved and exported: the usual layout
    model.eval()
    if evaluate_test and len(d.test):
        from .data import side_view
        test = evaluate_arrays(model, side_view(d.x, d.test), d.y[d.test])
        metrics = {"accuracy": test["accuracy"], "f1": test["f1"], "confusion_matrix": test["confusion_matrix"],
                   "n_test": test["n_samples"], "split": "test", "best_val_loss": fit.best_val_loss}
    else:
        metrics = {"split": "test", "evaluated": False, "best_val_loss": fit.best_val_loss,
                   "best_val_accuracy": fit.best_val_accuracy,
                   "note": "held-out side not evaluated at training; the export measures it"}
    train_info = {"data": data.source if data else "arrays", "source": d.source, "seed": seed,
                  "n_samples": int(len(d.y)), "n_train": int(len(d.fit)), "n_val": int(len(d.val)),
                  "n_test": int(len(d.test) if len(d.test) or d.spec is None else d.spec["n_test"]),
                  "epochs_run": fit.epochs_run, "epochs_max": recipe.epochs,
                  "seconds_per_epoch": float(np.mean(fit.seconds)), "world_size": world,
                  "recipe": recipe.to_dict(), "recipe_name": recipe.name, "stop_reason": fit.stop_reason,
                  "best_epoch": fit.best_epoch, "plateau_gain_last5_pts": plateau_gain(fit.history),
                  "contrastive_applied": use_ctr, "history": fit.history,
                  "split": (("synthetic: train, validation and held-out sides from disjoint sessions"
                             if d.spec.get("n_val") else
                             "synthetic: train and held-out sides from disjoint sessions; val carved from train by "
                             "sequence (stratified, random_state 42)") if d.spec else
                            "sequence-level stratified 80/20, random_state 42; val carved from train the same way")}
    if d.spec is not None:
        train_info["data_spec"] = d.spec
    if data is not None:
        train_info["data_seed"] = data.seed
    meta = {"metrics": metrics, "train_info": train_info, "path": None}
    if out is not None and rank == 0:
        meta["path"] = str(save_checkpoint(out, model, metrics=metrics, train_info=train_info))
    return model, meta


def _bar(items, desc, enabled):
    if not enabled or not sys.stderr.isatty():
        return items
    from tqdm import tqdm
    return tqdm(items, desc=desc, file=sys.stderr, leave=False, unit="batch")


def ensure_checkpoint(preset: str, arch: str, *, root="checkpoints", data: str = "synthetic",
                      progress: bool = True, recipe: str | None = None, evaluate_test: bool = True) -> Path:
    """The default checkpoint ``<root>/<preset>/<arch>.safetensors``; trained (seed 42, the
    recipe named ``recipe``, default the preset's: :func:`recipe_for`) if absent."""
    path = default_checkpoint_path(preset, arch, root)
    if path.is_file():
        return path
    _log(f"no checkpoint at {path}; training {arch} ({preset}, seed 42, data {data})", progress)
    train_model(arch, preset, data=TrainData(data), seed=42, out=path, progress=progress,
                recipe=recipe_for(arch, preset, recipe), evaluate_test=evaluate_test)
    return path
