"""TorchScript export: ``torch.jit.trace`` + ``torch.jit.freeze``, metadata in ``_extra_files``.

``torch.jit.trace``/``freeze``/``load`` are deprecated in torch 2.13 but still supported; we use
them because deployment targets still load TorchScript. Their DeprecationWarnings are not
silenced: they are recorded in the artifact record (``deprecations``) and stay visible to any
warnings filter the caller has.
"""
from __future__ import annotations

import copy
from pathlib import Path

import torch

from ...artifacts import TS_EXTRA_FILE
from ...warninglines import caught_warnings, message_lines


def export_torchscript(model: torch.nn.Module, path: Path, example: torch.Tensor, metadata: str,
                       *, freeze: bool = True) -> dict:
    """Trace ``model`` (an eval copy) at ``example``, freeze it, save with the metadata."""
    m = copy.deepcopy(model).eval()
    with caught_warnings(reemit=True) as caught:
        with torch.no_grad():
            # check_trace is replaced by our own parity check at batch 1, 2 and 7
            traced = torch.jit.trace(m, (example,), check_trace=False, strict=True)
            if freeze:
                # folds BatchNorm into the convolutions and inlines the weights as constants
                traced = torch.jit.freeze(traced)
        torch.jit.save(traced, str(path), _extra_files={TS_EXTRA_FILE: metadata})
    return {"path": Path(path).name, "runtime": "torchscript", "precision": "fp32",
            "frozen": freeze, "deprecations": message_lines(caught)}
