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

One job per module: ``recipe`` (settings, bounds, named recipes), ``dataset`` (what is trained on,
split once), ``loop`` (the epochs), ``evaluate`` (metrics on arrays), ``distributed`` (torchrun),
``summary`` (how a checkpoint was trained, for reports), ``runs`` (one run and its checkpoint).
"""
from __future__ import annotations

from .dataset import Prepared, TrainData, prepare, prepare_arrays
from .distributed import dist_info, is_main_process
from .evaluate import evaluate_arrays, predict_logits
from .loop import batch_augmenter, contrastive_loss
from .recipe import BATCH_SIZE, PRESET_LR, PRESET_RECIPE, RECIPE_BOUNDS, RECIPES, Recipe, recipe_for, validate_recipe
from .runs import default_checkpoint_path, ensure_checkpoint, train_model
from .summary import plateau_gain, recipe_name_of, training_summary

__all__ = ["BATCH_SIZE", "PRESET_LR", "PRESET_RECIPE", "RECIPES", "RECIPE_BOUNDS", "Prepared", "Recipe", "TrainData", "batch_augmenter",
           "contrastive_loss", "default_checkpoint_path", "dist_info", "ensure_checkpoint", "evaluate_arrays",
           "is_main_process", "plateau_gain", "predict_logits", "prepare", "recipe_name_of", "training_summary", "prepare_arrays", "recipe_for", "train_model",
           "validate_recipe"]
