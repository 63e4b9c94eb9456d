"""MACs per ``nn.Conv2d`` / ``nn.Linear`` module of a float PyTorch model, from forward hooks at
batch 1: the denominator of every torch-side int8 census (TorchScript FX, PT2E), attributed by
module name to what the quantised model runs."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn


def float_module_macs(model: nn.Module, example) -> dict[str, int]:
    """MACs per Conv2d / Linear module (by name) at batch 1, from forward hooks."""
    example = torch.as_tensor(np.asarray(example, dtype=np.float32))
    macs: dict[str, int] = {}
    hooks = []
    for name, mod in model.named_modules():
        if isinstance(mod, nn.Conv2d):
            def hook(m, inp, out, name=name):
                per = (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]
                macs[name] = macs.get(name, 0) + int(out[0].numel()) * per
        elif isinstance(mod, nn.Linear):
            def hook(m, inp, out, name=name):
                macs[name] = macs.get(name, 0) + int(out[0].numel()) * m.in_features
        else:
            continue
        hooks.append(mod.register_forward_hook(hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(example[:1])
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    return macs
