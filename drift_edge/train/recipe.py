"""Training recipes: the paper's ("Computational aspects") per architecture, the named
recipes (``paper``, ``plateau``) and the bounds every setting is validated against."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from ..data.augment import DEFAULT_AUGMENT, NO_AUGMENT, Augment
from ..errors import BadInput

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

