"""One training run (:func:`train_model`) and the default checkpoint it writes or reuses."""
from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import BadInput
from .dataset import Prepared, TrainData, _inputs_of, prepare
from .distributed import dist_info
from .evaluate import evaluate_arrays
from .loop import TRAIN_MEMORY_FORMAT, _fit, _log
from .recipe import Recipe, recipe_for
from .summary import plateau_gain


def default_checkpoint_path(preset: str, arch: str, root="checkpoints") -> Path:
    return Path(root) / preset / f"{arch}.safetensors"


def _model_for(arch: str, preset: str, overrides: Mapping[str, Any], d: Prepared | None, data: TrainData | None,
               with_test: bool = True):
    """The config of the run (classes taken from the data) and the dataset, loaded unless given."""
    from ..models import make_config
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
    from ..checkpoint import save_checkpoint
    from ..models import model_from_config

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
        from ..data import side_view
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
