"""Grad-CAM as in the paper (Eqs. 9-10): channel weights from globally averaged gradients
of the class logit, ReLU of the weighted sum of activations, bilinear upsampling to the input.

Maps are taken on the last convolutional feature map of each stream (``enc_x``, ``enc_r``)
and of the differential branch (``diff``), whichever the architecture has.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

TARGETS = {"raw stream": "enc_x", "ratio stream": "enc_r", "differential branch": "diff"}


def gradcam(model: torch.nn.Module, x: torch.Tensor, class_idx: int | None = None) -> dict:
    """Return ``{target name: cam [N, H, W] in [0, 1]}`` and the logits used.

    ``class_idx`` None explains each sample's predicted class.
    """
    model.eval()
    acts: dict[str, torch.Tensor] = {}
    handles = []
    for label, attr in TARGETS.items():
        module = getattr(model, attr, None)
        if module is None:
            continue
        def hook(_m, _inp, out, label=label):
            out.retain_grad()
            acts[label] = out
        handles.append(module.register_forward_hook(hook))
    try:
        with torch.enable_grad():
            logits = model(x)
            idx = logits.argmax(1) if class_idx is None else torch.full((x.shape[0],), int(class_idx))
            model.zero_grad(set_to_none=True)
            logits.gather(1, idx.view(-1, 1)).sum().backward()
    finally:
        for h in handles:
            h.remove()
    maps = {}
    for label, a in acts.items():
        alpha = a.grad.mean(dim=(2, 3), keepdim=True)              # Eq. (9)
        cam = torch.relu((alpha * a).sum(1, keepdim=True))          # Eq. (10)
        cam = F.interpolate(cam, size=x.shape[-2:], mode="bilinear", align_corners=False)[:, 0]
        peak = cam.flatten(1).max(1).values.clamp_min(1e-12).view(-1, 1, 1)
        maps[label] = (cam / peak).detach()
    return {"maps": maps, "logits": logits.detach(), "class_idx": idx.detach()}


def false_colour(x: torch.Tensor, band_names: list[str]) -> torch.Tensor:
    """An RGB composite [N, H, W, 3] in [0, 1]: NIR-red-green where the sensor has them
    (the standard vegetation/soil false colour), else the first three bands."""
    names = [n.lower() for n in band_names]
    want = ["nir", "red", "green"]
    idx = [names.index(w) for w in want] if all(w in names for w in want) else \
        [0, min(1, x.shape[1] - 1), min(2, x.shape[1] - 1)]
    rgb = x[:, idx].permute(0, 2, 3, 1).clone()
    lo = rgb.flatten(1, 2).quantile(0.02, dim=1).view(-1, 1, 1, 3)
    hi = rgb.flatten(1, 2).quantile(0.98, dim=1).view(-1, 1, 1, 3)
    return ((rgb - lo) / (hi - lo).clamp_min(1e-6)).clamp(0, 1)
