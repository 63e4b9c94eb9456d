"""Presets fix backbone, width, input size, sensor and ratio pairs (docs/models-and-training.md, "Models", "Presets").

- ``paper``: the published size. ResNet-50-style bottleneck encoders (3-4-6-3, D=2048) at
  224x224, all 30 ordered ratios, an MLP head with 384 hidden units and a *depthwise* 3x3
  refinement in the differential branch (a full 3x3 conv at D=2048 would add 37.7M
  parameters, which the published 48.67M rules out).
- ``edge``: ResNet-18-style basic-block encoders (2-2-2-2, D=512) at 128x128 with the
  paper's full Conv3x3 differential refinement: the model to put on a robot.
- ``tiny``: one basic block per stage, width 8, 32x32; seconds to train and export.
"""
from __future__ import annotations

from ..errors import BadInput
from .backbones import BackboneSpec

PRESETS: dict[str, dict] = {
    "paper": dict(
        sensor="rededge-p",
        backbone=BackboneSpec(block="bottleneck", layers=(3, 4, 6, 3), width=64, stem="imagenet"),
        input_size=(224, 224), ratio_pairs="all", eps=1e-3, ratio_clamp=50.0,
        head_hidden=384, head_dropout=0.2, diff_groups="depthwise",
    ),
    "edge": dict(
        sensor="rededge-p",
        backbone=BackboneSpec(block="basic", layers=(2, 2, 2, 2), width=64, stem="imagenet"),
        input_size=(128, 128), ratio_pairs="all", eps=1e-3, ratio_clamp=50.0,
        head_hidden=256, head_dropout=0.2, diff_groups="full",
    ),
    "tiny": dict(
        sensor="rededge-p",
        backbone=BackboneSpec(block="basic", layers=(1, 1, 1, 1), width=8, stem="small"),
        input_size=(32, 32), ratio_pairs="all", eps=1e-3, ratio_clamp=50.0,
        head_hidden=32, head_dropout=0.0, diff_groups="full",
    ),
}

# Published reference figures (paper, "Computational aspects" and Table I; Intel i7-10700).
PUBLISHED = {
    "params_m": {"raw-only": 24.6, "ratio-only": 24.6, "drift": 48.67},
    "gflops": {"raw-only": (4.1, 4.2), "ratio-only": (4.1, 4.2), "drift": 8.34},
    "latency_ms": {"drift": {"1": 180.77, "16": 71.21}},
    "throughput_ips": {"drift": {"16": 14.04}},
    "accuracy_pct": {"raw-only": (78.95, 0.11), "ratio-only": (85.70, 1.00),
                     "concat-fusion": (87.72, 0.15), "drift": (94.50, 0.80)},
    "f1": {"raw-only": (0.714, 0.03), "ratio-only": (0.875, 0.01),
           "concat-fusion": (0.863, 0.10), "drift": (0.93, 0.02)},
    "cpu": "Intel i7-10700",
}


def list_presets() -> list[str]:
    return sorted(PRESETS)


def get_preset(name: str) -> dict:
    try:
        return dict(PRESETS[name])
    except KeyError:
        raise BadInput(f"unknown preset {name!r}; valid presets: {', '.join(list_presets())}") from None
