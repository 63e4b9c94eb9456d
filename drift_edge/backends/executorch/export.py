"""fp32 ``.pte``: ``torch.export`` (strict=False, batch 1) -> ``to_edge_transform_and_lower`` with
the XNNPACK partitioner -> ``to_executorch()``; the drift-edge metadata JSON embedded as the
constant method ``drift_edge_metadata`` (:mod:`.session`), the file written atomically (a
temporary file beside it, fsynced, ``os.replace``d into place). A host where ExecuTorch cannot
build or run gets a skip record; a failed lowering a ``failed`` record with its error (a full
disk stops the export)."""
from __future__ import annotations

import copy
import time
import traceback
from pathlib import Path

from ...errors import storage_error
from ...fileio import atomic_write_bytes
from . import availability
from .availability import METADATA_METHOD

LOWERING = "to_edge_transform_and_lower(partitioner=[XnnpackPartitioner()]) -> to_executorch()"


def export_program(model, example):
    """``torch.export`` of an eval copy at batch 1 (a ``GraphModule`` from PT2E as it is)."""
    import torch
    m = model if isinstance(model, torch.fx.GraphModule) else copy.deepcopy(model).eval()
    x = example.detach().to(torch.float32).contiguous()[:1]
    with torch.no_grad():
        return torch.export.export(m, (x,), strict=False)


def lower(ep, metadata_json: str, total_macs: int):
    """``(ExecutorchProgramManager, census)``: the program lowered to XNNPACK, and what was delegated."""
    from executorch.backends.xnnpack.partition.xnnpack_partitioner import XnnpackPartitioner
    from executorch.exir import to_edge_transform_and_lower

    from .census import delegation_census
    edge = to_edge_transform_and_lower(ep, partitioner=[XnnpackPartitioner()],
                                       constant_methods={METADATA_METHOD: metadata_json})
    census = delegation_census(edge.exported_program().graph_module, total_macs)
    return edge.to_executorch(), census


def build_pte(ep, path, metadata_json: str, total_macs: int) -> dict:
    """Lower ``ep`` and write ``path``; the record fields of the build (timing, census)."""
    t0 = time.perf_counter()
    prog, census = lower(ep, metadata_json, total_macs)
    lower_s = time.perf_counter() - t0
    atomic_write_bytes(path, prog.buffer)
    return {"lowering": LOWERING, "lower_s": round(lower_s, 3), "xnnpack": census,
            "delegated_mac_share": census["delegated_mac_share"], "batch_range": [1, 1]}


def failed_fields(e: BaseException) -> dict:
    msg = str(e).strip()
    return {"status": "failed", "error": f"{type(e).__name__}: {msg.splitlines()[0][:300] if msg else ''}",
            "traceback": traceback.format_exc(limit=6)}


def versions() -> dict:
    import torch
    return {"torch": torch.__version__, "executorch": availability.executorch_version()}


def export_pte(model, path, example, metadata_json: str) -> dict:
    """Write the fp32 ``.pte`` at ``path``; the record's own fields (``status`` only where it was
    skipped or failed: the export validates the file through :func:`.session.file_session`)."""
    ok, why = availability.export_available()
    if not ok:
        return {"status": "skipped", "reason": why}
    from .census import graph_macs
    try:
        t0 = time.perf_counter()
        ep = export_program(model, example)
        export_s = time.perf_counter() - t0
        rec = build_pte(ep, path, metadata_json, graph_macs(ep.graph_module))
    except Exception as e:  # noqa: BLE001 - a lowering failure is a record, not a crash
        if storage_error(e) is not None:
            raise
        Path(path).unlink(missing_ok=True)
        return failed_fields(e)
    return {"exporter": "torch.export.export (strict=False), batch 1", "export_s": round(export_s, 3), **rec,
            "versions": versions()}
