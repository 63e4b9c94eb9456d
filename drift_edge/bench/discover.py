"""What to time: one :class:`Variant` per verified artifact of ``<exports>/<preset>/<arch>/``.

Discovery goes through :mod:`drift_edge.artifacts` only (schema, containment, sha256), so the
bench never times a file outside its export folder or one that changed after export; each worker
re-verifies the artifact it loads (that is part of its cold start).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..artifacts import artifact_bytes
from ..errors import BadInput

#: per-artifact manifest fields carried into bench records (``retention``: the export's paired
#: comparison with fp32, drift_edge.retention, so ``check --results`` judges from the results alone)
CARRIED = ("accuracy", "accuracy_delta", "top1_agreement", "int8_mac_share", "retention")


def _float_convs(rec: dict) -> int | None:
    """Float convolutions the optimised graph keeps that no fallback asked for (ONNX Runtime census;
    OpenVINO census), None when the export recorded no census."""
    for key in ("ort_optimized_census", "ov_census"):
        c = rec.get(key)
        if isinstance(c, dict) and isinstance(c.get("float_conv_unexpected"), int):
            return c["float_conv_unexpected"]
    return None


@dataclass
class Variant:
    arch: str
    preset: str
    runtime: str
    precision: str
    manifest: str | None          # the export's manifest.json (None: random-init eager model)
    artifact: str | None          # the verified file (checkpoint for eager torch)
    input_shape: list             # [B, H, W] (no batch)
    weights: str = "trained"
    status: str = "ok"
    sha256: str | None = None
    file_bytes: int | None = None
    params: int | None = None
    gflops: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple:
        return (self.arch, self.runtime, self.precision)

    @property
    def name(self) -> str:
        return f"{self.arch} {self.runtime}:{self.precision}"


def discover_variants(exports, preset: str, archs: list[str], runtimes: list[str], precisions: list[str],
                      *, random_init: bool = False, allow_code: bool = False) -> tuple[list[Variant], list[dict]]:
    """Variants to time and the listed artifacts that cannot be (no file written). Without
    exports and with ``random_init``: eager torch only, untrained. A TorchScript or .pt2
    artifact not made by this installation is refused (BadInput) unless ``allow_code``
    (drift_edge.trust): before any work, not in a worker."""
    from ..artifacts import find_exports
    from ..trust import require_trusted
    if random_init:  # explicit: eager torch with untrained weights, exports are not read
        return _random_init_variants(preset, archs, runtimes, precisions), []
    variants, skipped = [], []
    for e in find_exports(exports, preset, archs):
        m = e.manifest
        common = dict(arch=e.arch, preset=preset, manifest=str(e.manifest_path), input_shape=e.input_shape,
                      weights=e.weights, params=m.get("params"), gflops=m.get("gflops"))
        if "torch" in runtimes and "fp32" in precisions:
            ck = e.checkpoint()
            variants.append(Variant(runtime="torch", precision="fp32", artifact=str(ck), status="ok",
                                    sha256=m["checkpoint"]["sha256"], file_bytes=m["checkpoint"]["bytes"], **common))
        for rec in e.records:
            rt, prec = rec["runtime"], rec["precision"]
            if rt not in runtimes or prec not in precisions:
                continue
            status = rec.get("status", "ok")
            if rec.get("sha256") is None:
                skipped.append({"arch": e.arch, "runtime": rt, "precision": prec, "status": status,
                                "reason": rec.get("reason") or "artifact file not written", "error": rec.get("error")})
                continue
            require_trusted(rt, rec, str(e.folder / rec["path"]), allow_code)
            art = e.verify(rec)
            variants.append(Variant(runtime=rt, precision=prec, artifact=str(art.path), status=status,
                                    sha256=rec["sha256"], file_bytes=artifact_bytes(rec),
                                    extra={**{k: rec.get(k) for k in CARRIED},
                                           "float_conv_unexpected": _float_convs(rec)}, **common))
    if not variants:
        raise BadInput(f"no artifact under {exports}/{preset} matches --runtime {','.join(runtimes)} "
                       f"--precision {','.join(precisions)}")
    return variants, skipped


def _random_init_variants(preset, archs, runtimes, precisions) -> list[Variant]:
    if "torch" not in runtimes or "fp32" not in precisions:
        raise BadInput("--random-init benches eager torch fp32 only; include --runtime torch --precision fp32")
    from ..complexity import count_gflops, count_params
    from ..models import create_model
    out = []
    for arch in archs:
        model = create_model(arch, preset)
        shape = list(model.config.input_shape)[1:]
        out.append(Variant(arch=arch, preset=preset, runtime="torch", precision="fp32", manifest=None,
                           artifact=None, input_shape=shape, weights="random-init", params=count_params(model),
                           gflops=round(count_gflops(model, model.config.input_shape), 6)))
    return out
