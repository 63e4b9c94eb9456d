"""The OpenVINO backend's session: the IR compiled for CPU (:mod:`.compiled`), verified bytes
when the artifact is in a manifest."""
from __future__ import annotations

from ...artifacts import Artifact
from ...errors import BadInput
from ...telemetry import disable_telemetry
from ..base import Session
from .availability import reason_of

RUNTIME = "openvino"
PRECISIONS = ("fp32", "bf16", "int8-static")


def open_artifact(art: Artifact, threads: int | None = None, spin: bool = True) -> Session:
    """The IR compiled for CPU with the record's precision (``fp32`` is the f32 hint, never the
    host default; ``bf16`` records point at the same ``model.xml``), latency hint, one stream and
    ``threads`` inference threads, read back from the compiled model. ``spin`` does not apply."""
    disable_telemetry()
    from .compiled import compile_ir
    try:
        data = (art.read_verified(), art.read_companion(0)) if art.verified else None
        c = compile_ir(art.path, threads=threads, precision=art.precision, batch=1, verify=not art.verified,
                       data=data)
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - OpenVINO raises its own RuntimeError types
        raise BadInput(f"{art.path}: OpenVINO cannot compile it: {reason_of(e)}") from None
    rec = c.record()
    return Session(c, {"threads_in_force": c.threads_in_force, "execution_precision": c.execution_precision,
                       "openvino": rec, "input_shape": c.input_shape()})
