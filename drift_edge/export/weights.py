"""The weights an export starts from: a checkpoint (the default one trained where missing) or,
only when asked and said loudly, random-init weights."""
from __future__ import annotations

from pathlib import Path

import torch

from ..errors import BadInput
from .options import TRAINABLE_PRESETS
from .progress import say

RANDOM_INIT_BANNER = ("WARNING: exporting RANDOM-INIT (untrained) weights for {arch} ({preset}): "
                      "for latency work only, its predictions are meaningless; manifest weights='random-init'")


def resolve_weights(arch: str, preset: str, *, checkpoint=None, random_init: bool = False,
                    checkpoints_root="checkpoints", progress: bool = True):
    """Return ``(model.eval(), weights, source_path | None, checkpoint_meta)``.

    Random weights are never used silently: only with ``random_init=True``, announced loudly."""
    from ..checkpoint import load_checkpoint
    from ..models import create_model

    if checkpoint is not None and random_init:
        raise BadInput("--checkpoint and --random-init are mutually exclusive")
    if random_init:
        say(progress, RANDOM_INIT_BANNER.format(arch=arch, preset=preset), loud=True)
        with torch.random.fork_rng(devices=[]):  # deterministic, without touching the caller's RNG
            torch.manual_seed(0)
            model = create_model(arch, preset).eval()
        return model, "random-init", None, {}
    if checkpoint is None:
        try:
            from ..train import default_checkpoint_path, ensure_checkpoint
        except ImportError as e:
            raise BadInput(f"no checkpoint given and drift_edge.train is unavailable ({e}); "
                           "pass --checkpoint PATH or --random-init") from None
        path = Path(default_checkpoint_path(preset, arch, root=checkpoints_root))
        if not path.is_file():
            if preset not in TRAINABLE_PRESETS:
                raise BadInput(f"no checkpoint for {preset}/{arch} at {path}; run `drift-edge train "
                               f"--preset {preset} --arch {arch}`, pass --checkpoint PATH, or --random-init "
                               "for latency-only work")
            say(True, f"no checkpoint for {preset}/{arch} at {path}: training one on synthetic data "
                       "first (drift_edge.train.ensure_checkpoint, seed 42)")
            path = Path(ensure_checkpoint(preset, arch, root=checkpoints_root, data="synthetic",
                                          progress=progress))
        checkpoint = path
    model, meta = load_checkpoint(checkpoint)
    cfg = model.config
    if cfg.arch != arch:
        raise BadInput(f"checkpoint {checkpoint} holds {cfg.arch}, not {arch}")
    if cfg.preset != preset:
        raise BadInput(f"checkpoint {checkpoint} is for preset {cfg.preset}, not {preset}")
    weights = meta.get("weights", "trained")
    if weights == "random-init":
        say(progress, RANDOM_INIT_BANNER.format(arch=arch, preset=preset) + f" (from {checkpoint})", loud=True)
    return model.eval(), weights, Path(checkpoint), meta
