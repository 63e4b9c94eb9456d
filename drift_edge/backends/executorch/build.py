"""ExecuTorch's build verbs (:class:`drift_edge.backends.base.Builder`): the fp32 ``.pte``
(torch.export, lowered to XNNPACK: :mod:`.export`), its embedded metadata and file session
(:mod:`.session`), and its int8-static ``.pte`` along the one ladder (:mod:`.int8`). A host
without ExecuTorch gets skip records."""
from __future__ import annotations

from pathlib import Path

from ..base import Session

RUNTIME = "executorch"


def export_fp32(job, path: Path) -> dict:
    from .export import export_pte
    return export_pte(job.model, path, job.example, job.metadata_json)


def read_metadata(path) -> str:
    from .session import read_metadata as read
    return read(path)


def file_session(path, threads: int | None = None) -> Session:
    from .session import file_session as open_file
    return open_file(path, threads)


def int8(job) -> list[dict]:
    if "static" not in job.modes:
        return []
    from .int8 import executorch_static_variant
    job.say(f"  {job.arch}: ExecuTorch int8 (PT2E XNNPACKQuantizer) + XNNPACK")
    return [executorch_static_variant(job.model, job.stage, calib_x=job.calib_x, eval_x=job.eval_x,
                                      eval_y=job.eval_y, metadata=dict(job.metadata), weights=job.weights)]
