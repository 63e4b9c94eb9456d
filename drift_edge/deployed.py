"""What can be run out of an export: one :class:`Deployed` per verified artifact (and the eager
checkpoint), found one way for every consumer that runs variants (bench, check, robustness).

Discovery goes through :mod:`drift_edge.artifacts` only (schema, containment, a full sha256 of
every file now) and :mod:`drift_edge.trust` (TorchScript and ``.pt2`` not made by this
installation are code, refused unless ``allow_code``), so no consumer times or evaluates a file
outside its export folder or one that changed after export.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .artifacts import find_exports
from .records import ArtifactRecord

#: eager PyTorch fp32 from the export's checkpoint: the reference every artifact is compared with
EAGER = ("torch", "fp32")


@dataclass(frozen=True)
class Deployed:
    """One variant of an export that can be run: which model, which runtime and precision, and the
    verified file (the checkpoint for eager torch; ``None`` for a random-init model built in
    memory). ``record``: the artifact's manifest record (None for the checkpoint)."""
    arch: str
    preset: str
    runtime: str
    precision: str
    status: str
    weights: str                    # "trained" | "random-init"
    path: Path | None
    manifest_path: Path | None      # None: a random-init model, no export
    sha256: str | None = None
    bytes: int | None = None
    input_shape: tuple[int, ...] = ()    # (bands, H, W), no batch
    params: int | None = None
    gflops: float | None = None
    record: ArtifactRecord | None = field(default=None, repr=False, compare=False)
    manifest: Mapping = field(default_factory=dict, repr=False, compare=False)

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.arch, self.runtime, self.precision)

    @property
    def name(self) -> str:
        return f"{self.arch} {self.runtime}:{self.precision}"

    @property
    def is_int8(self) -> bool:
        return self.precision.startswith("int8")


def deployed_variants(exports, preset: str, archs: Iterable[str] | None = None, *,
                      runtimes: Iterable[str] | None = None, precisions: Iterable[str] | None = None,
                      statuses: Iterable[str] | None = None, eager: bool = False,
                      allow_code: bool = False) -> tuple[list[Deployed], list[dict]]:
    """The variants of ``<exports>/<preset>/<arch>/manifest.json`` (``archs`` None: every export
    of the preset) of the runtimes and precisions asked (None: all), and one skip row
    ``{arch, runtime, precision, path, status, reason, error}`` per listed artifact that cannot be
    run: no file written, or (``statuses`` given) a status outside them. ``eager``: the export's
    verified checkpoint first, as eager torch fp32. A record that leaves its folder, does not match
    its hash or is untrusted code raises BadInput: refused, not skipped."""
    from .trust import require_trusted
    rts = None if runtimes is None else set(runtimes)
    prs = None if precisions is None else set(precisions)
    sts = None if statuses is None else set(statuses)
    variants, skipped = [], []
    for e in find_exports(exports, preset, None if archs is None else list(archs)):
        m = e.manifest
        common = dict(arch=e.arch, preset=preset, weights=e.weights, manifest_path=e.manifest_path,
                      input_shape=tuple(e.input_shape), params=m.get("params"), gflops=m.get("gflops"), manifest=m)
        if eager and (rts is None or EAGER[0] in rts) and (prs is None or EAGER[1] in prs):
            ck = m["checkpoint"]
            variants.append(Deployed(runtime=EAGER[0], precision=EAGER[1], status="ok", path=e.checkpoint(),
                                     sha256=ck["sha256"], bytes=ck["bytes"], **common))
        for rec in e.records:
            rt, prec, status = rec.runtime, rec.precision, rec.status
            if (rts is not None and rt not in rts) or (prs is not None and prec not in prs):
                continue
            row = {"arch": e.arch, "runtime": rt, "precision": prec, "path": str(e.folder / rec.path),
                   "status": status, "error": rec.error}
            if sts is not None and status not in sts:
                skipped.append({**row, "reason": rec.error or rec.reason or f"status {status}"})
                continue
            if not rec.has_file:
                skipped.append({**row, "reason": rec.reason or "artifact file not written"})
                continue
            require_trusted(rt, rec, str(e.folder / rec.path), allow_code, e)
            art = e.verify(rec)
            variants.append(Deployed(runtime=rt, precision=prec, status=status, path=art.path, sha256=rec.sha256,
                                     bytes=rec.total_bytes, record=rec, **common))
    return variants, skipped
