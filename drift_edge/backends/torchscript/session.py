"""The TorchScript backend's session: a traced archive loaded with its embedded metadata, run in
eval mode under inference mode with the thread count asked for (:func:`open_artifact` for a verified
artifact, :func:`file_session` for a file not yet in a manifest: export validation and the int8
evaluation). No quantised engine is set: the deploy session has the process's default."""
from __future__ import annotations

import io

from ...artifacts import TS_EXTRA_FILE, Artifact
from ...errors import BadInput, reason_line
from ..base import Session, text_of, torch_call

RUNTIME = "torchscript"
PRECISIONS = ("fp32", "int8-dynamic", "int8-static")


def file_session(model, threads: int | None = None, *, where=None) -> Session:
    """The TorchScript session that deploys, on ``model`` (a path or the archive's bytes): what
    export validation and the int8 evaluation open on a file that is not in a manifest yet, so that
    what they measure is what :func:`open_artifact` runs (in eval mode, under inference mode, with
    the quantised engine the process has: the deploy session sets none, so neither does this).
    ``info["embedded_metadata"]``: the archive's metadata text. A corrupt archive: BadInput."""
    import torch
    extra = {TS_EXTRA_FILE: ""}
    src = io.BytesIO(model) if isinstance(model, (bytes, bytearray)) else str(model)
    try:
        module = torch.jit.load(src, map_location="cpu", _extra_files=extra)
    except Exception as e:  # noqa: BLE001 - RuntimeError on corrupt archives
        raise BadInput(f"{where or model}: TorchScript cannot load it: {reason_line(e)}") from None
    module.eval()
    return Session(torch_call(module, threads), {"threads_in_force": threads or torch.get_num_threads(),
                                                  "interop_threads": torch.get_num_interop_threads(),
                                                  "embedded_metadata": text_of(extra[TS_EXTRA_FILE])})


def open_artifact(art: Artifact, threads: int | None = None, spin: bool = True) -> Session:
    data = art.read_verified()
    session = file_session(data, threads, where=art.path)
    del data
    session.info["execution_precision"] = art.precision
    return session
