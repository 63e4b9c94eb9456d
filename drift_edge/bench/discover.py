"""What to time: one :class:`~drift_edge.deployed.Deployed` per verified artifact of
``<exports>/<preset>/<arch>/`` (:mod:`drift_edge.deployed`, the one discovery), plus what a bench
record carries from the manifest. Each worker re-verifies the artifact it loads (that is part of
its cold start).
"""
from __future__ import annotations

from ..deployed import Deployed, deployed_variants
from ..errors import BadInput
from ..records import ArtifactRecord

#: per-artifact manifest fields carried into bench records (``retention``: the export's paired
#: comparison with fp32, drift_edge.retention, so ``check --results`` judges from the results alone)
CARRIED = ("accuracy", "accuracy_delta", "top1_agreement", "int8_mac_share", "retention")


def _float_convs(rec: ArtifactRecord | None) -> int | None:
    """Float convolutions ONNX Runtime's optimised graph keeps that no fallback asked for (its
    census), None when the export recorded none (OpenVINO's census, ``int8_mac_share`` from the
    executed graph, counts multiply-adds instead)."""
    c = None if rec is None else rec.extra("ort_optimized_census")
    return c["float_conv_unexpected"] if isinstance(c, dict) and isinstance(c.get("float_conv_unexpected"), int) else None


def carried(v: Deployed) -> dict:
    """The manifest fields a bench record of ``v`` carries (:data:`CARRIED`, and the float
    convolutions ONNX Runtime's optimiser kept)."""
    rec = v.record
    if rec is None:
        return {**{k: None for k in CARRIED}, "float_conv_unexpected": None}
    r = rec.retention
    return {"accuracy": r.accuracy, "accuracy_delta": r.accuracy_delta, "top1_agreement": r.top1_agreement,
            "int8_mac_share": rec.int8_mac_share, "retention": None if r.stats is None else dict(r.stats),
            "float_conv_unexpected": _float_convs(rec)}


def discover_variants(exports, preset: str, archs: list[str], runtimes: list[str], precisions: list[str],
                      *, random_init: bool = False, allow_code: bool = False) -> tuple[list[Deployed], list[dict]]:
    """Variants to time (:func:`drift_edge.deployed.deployed_variants`, eager torch from the
    checkpoint first) and the listed artifacts that cannot be (no file written). Every status is
    timed: a variant that failed its accuracy tolerance still has a latency a user may weigh.
    Without exports and with ``random_init``: eager torch only, untrained. A TorchScript or .pt2
    artifact not made by this installation is refused (BadInput) unless ``allow_code``
    (drift_edge.trust): before any work, not in a worker."""
    if random_init:  # explicit: eager torch with untrained weights, exports are not read
        return _random_init_variants(preset, archs, runtimes, precisions), []
    variants, skipped = deployed_variants(exports, preset, archs, runtimes=runtimes, precisions=precisions,
                                          eager=True, allow_code=allow_code)
    if not variants:
        raise BadInput(f"no artifact under {exports}/{preset} matches --runtime {','.join(runtimes)} "
                       f"--precision {','.join(precisions)}")
    return variants, skipped


def _random_init_variants(preset, archs, runtimes, precisions) -> list[Deployed]:
    if "torch" not in runtimes or "fp32" not in precisions:
        raise BadInput("--random-init benches eager torch fp32 only; include --runtime torch --precision fp32")
    from ..complexity import count_gflops, count_params
    from ..models import create_model
    out = []
    for arch in archs:
        model = create_model(arch, preset)
        out.append(Deployed(arch=arch, preset=preset, runtime="torch", precision="fp32", status="ok",
                            weights="random-init", path=None, manifest_path=None,
                            input_shape=tuple(model.config.input_shape[1:]), params=count_params(model),
                            gflops=round(count_gflops(model, model.config.input_shape), 6)))
    return out
