"""TorchScript's build verbs (:class:`drift_edge.backends.base.Builder`): the fp32 archive (trace
+ freeze: :mod:`.export`), its embedded metadata, the file session that deploys
(:func:`.session.file_session`) and its int8 variants (torch.ao dynamic and FX static, built and
climbed with ONNX Runtime's: :mod:`drift_edge.backends.onnxruntime.variants`, whose measured
per-layer sensitivity it shares)."""
from __future__ import annotations

from pathlib import Path

from ..base import Session

RUNTIME = "torchscript"


def export_fp32(job, path: Path) -> dict:
    from .export import export_torchscript
    return export_torchscript(job.model, path, job.example, job.metadata_json)


def read_metadata(path) -> str | None:
    return file_session(path).info["embedded_metadata"]


def file_session(path, threads: int | None = None) -> Session:
    from .session import file_session as ts_session
    return ts_session(path, threads)


def int8(job) -> list[dict]:
    from ..onnxruntime.variants import int8_records
    return int8_records(job, RUNTIME)
