"""The AOTInductor (``.pt2``) backend's session: a package loaded from its verified bytes with
torch only (:mod:`.runtime`: zip checks, ISA check, a private extraction folder)."""
from __future__ import annotations

from ...artifacts import Artifact
from ...errors import BadInput, reason_line
from ..base import Session

RUNTIME = "pt2"
PRECISIONS = ("fp32", "int8-static")


def open_artifact(art: Artifact, threads: int | None = None, spin: bool = True) -> Session:
    """An AOTInductor package loaded from its verified bytes (torch only, no compiler); the thread
    count is set around each call and restored (:mod:`drift_edge.backends.pt2.runtime`); messages
    name the path as the user gave it."""
    from .runtime import load_pt2
    try:
        m = load_pt2(art.read_verified(), threads, label=art.shown)
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - torch raises RuntimeError on a corrupt package
        raise BadInput(f"{art.shown}: AOTInductor cannot load it: {reason_line(e)}") from None

    def run(x):
        return m(x)
    import torch
    return Session(run, {"threads_in_force": threads or torch.get_num_threads(),
                         "interop_threads": torch.get_num_interop_threads(), "execution_precision": art.precision,
                         "compiled_for_threads": m.compiled_for_threads, "cpu_isa": m.info.get("cpu_isa"),
                         "embedded_metadata": m.metadata_json})
