"""Parameter and FLOP counts. GFLOPs are fvcore's: one fused multiply-add counts as one
flop (fvcore's convention, the one the paper's 4.1-4.2 GFLOPs for a ResNet-50 matches)."""
from __future__ import annotations

import logging
import warnings

import torch


def count_params(model: torch.nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))


def count_gflops(model: torch.nn.Module, input_shape) -> float:
    """fvcore FLOPs (MACs) at the given input shape, in units of 1e9."""
    from fvcore.nn import FlopCountAnalysis

    was_training = model.training
    model.eval()
    x = torch.rand(*input_shape)
    logging.getLogger("fvcore").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        # fvcore traces the model; elementwise ops (ratios, abs) are not counted by fvcore
        warnings.simplefilter("ignore")
        analysis = FlopCountAnalysis(model, x)
        analysis.unsupported_ops_warnings(False).uncalled_modules_warnings(False)
        total = analysis.total()
    model.train(was_training)
    return total / 1e9


def model_record(arch: str, preset: str, **overrides) -> dict:
    from .models import create_model
    model = create_model(arch, preset, **overrides)
    cfg = model.config
    return {
        "arch": arch,
        "preset": preset,
        "params": count_params(model),
        "gflops": round(count_gflops(model, cfg.input_shape), 4),
        "input_shape": list(cfg.input_shape),
        "n_ratios": len(cfg.ratio_pairs) if model.uses_ratio else 0,
        "backbone": cfg.backbone.to_dict(),
        "sensor": cfg.sensor,
    }
