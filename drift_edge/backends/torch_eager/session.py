"""Eager PyTorch fp32, the reference every artifact is compared with, behind the same
:class:`~drift_edge.backends.base.Session` as an artifact: from an export's verified checkpoint
(:func:`open_artifact`) or from a model in memory (:func:`module_session`: random-init weights)."""
from __future__ import annotations

from ...artifacts import Artifact
from ..base import Session, torch_call

RUNTIME = "torch"
PRECISIONS = ("fp32",)


def module_session(model, threads: int | None = None) -> Session:
    """``model`` (an ``nn.Module``) in eval mode, run as every torch session is (:func:`torch_call`)."""
    import torch
    return Session(torch_call(model.eval(), threads),
                   {"threads_in_force": threads or torch.get_num_threads(),
                    "interop_threads": torch.get_num_interop_threads(), "execution_precision": "fp32"})


def open_artifact(art: Artifact, threads: int | None = None, spin: bool = True) -> Session:
    """The checkpoint ``art`` points at (contained and sha256-verified by its export), rebuilt with
    drift_edge.models (safetensors + JSON header: no code runs); ``spin`` does not apply."""
    from ...checkpoint import load_checkpoint
    model, _ = load_checkpoint(art.path)
    return module_session(model, threads)
