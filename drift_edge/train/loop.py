"""The epoch loop of one run: batches, the loss (cross-entropy, the optional contrastive term),
augmentation, validation after each epoch, early stopping and the best weights."""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from .dataset import Prepared
from .distributed import _broadcast_flags, _sync_buffers, is_main_process
from .evaluate import evaluate_arrays
from .recipe import Recipe

#: the memory layout of the model and its batches while training (the arithmetic is the same; the
#: checkpoint is saved in the usual layout). One training step of batch 16 at 1 thread on the AVX2
#: EPYC: edge raw-only 66.1 -> 54.2 ms per sample, edge DRIFT 147.0 -> 134.6 (oneDNN convolutions
#: run NHWC without reorders)
TRAIN_MEMORY_FORMAT = torch.channels_last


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
    from ..data import augment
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

    from ..data import side_view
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


def _bar(items, desc, enabled):
    if not enabled or not sys.stderr.isatty():
        return items
    from tqdm import tqdm
    return tqdm(items, desc=desc, file=sys.stderr, leave=False, unit="batch")
