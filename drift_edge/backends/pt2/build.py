"""AOTInductor's build verbs (:class:`drift_edge.backends.base.Builder`): the fp32 ``.pt2``
(torch.export + AOTInductor compile: :mod:`.export`; a host without a C++ compiler gets a skip
record), its embedded metadata (read from the package without loading it), the file session
(:func:`.runtime.load_pt2`, as :func:`.session.open_artifact` loads it) and its PT2E int8-static
package along the one ladder (:mod:`.int8`)."""
from __future__ import annotations

from pathlib import Path

from ..base import Session

RUNTIME = "pt2"


def export_fp32(job, path: Path) -> dict:
    from .export import export_pt2
    job.say(f"  {job.arch}: {Path(path).name}: torch.export + AOTInductor compile")
    return export_pt2(job.model, path, job.example, job.metadata_json)


def read_metadata(path) -> str | None:
    from .runtime import read_pt2_metadata
    return read_pt2_metadata(path)


def file_session(path, threads: int | None = None) -> Session:
    import torch

    from .runtime import load_pt2
    m = load_pt2(path, threads)
    return Session(m, {"threads_in_force": threads or torch.get_num_threads(),
                       "interop_threads": torch.get_num_interop_threads(),
                       "execution_precision": (m.metadata or {}).get("precision"),
                       "compiled_for_threads": m.compiled_for_threads, "cpu_isa": m.info.get("cpu_isa"),
                       "embedded_metadata": m.metadata_json})


def int8(job) -> list[dict]:
    if "static" not in job.modes:
        return []
    from .int8 import pt2e_static_variant
    job.say(f"  {job.arch}: PT2E int8 (torchao X86InductorQuantizer) + AOTInductor")
    return [pt2e_static_variant(job.model, job.stage, calib_x=job.calib_x, eval_x=job.eval_x, eval_y=job.eval_y,
                                metadata=dict(job.metadata), weights=job.weights)]
