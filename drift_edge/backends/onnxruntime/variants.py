"""``quantize_variants``: every ONNX Runtime and TorchScript int8 variant, its coverage and its
honest accuracy retention.

Three steps per variant, kept apart: *build* (quantise through the backend, save, census,
predictions from the saved file: :func:`.builds.build_variant`), *judge* (accuracy drop against
the tolerance: :func:`judge`, through the one ladder of :mod:`.ladder`) and *record* (the
manifest record). The settings are one frozen :class:`.settings.QuantSettings`.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path

from ..calibration import labelled_samples, select_calibration
from ..torch_macs import float_module_macs
from ..torchscript.quantize import run_torch
from ...records import tolerance_field
from ...errors import BadInput, storage_error
from ...fileio import sha256_file
from ...hostinfo import int8_saturates, isa_record
from ...warninglines import caught_warnings, warning_lines
from .builds import OnnxWork, QuantJob, build_variant, rank_sensitivity
from ...quantize.fallback import STAGES, Attempt, ladder
from ...quantize.ladder import (
    RANDOM_NOTE,
    Built,
    Staging,
    kept_suffix,
    passes,
    record_failure,
    record_fallback,
    run_ladder,
    shown_stats,
    tolerance_status,
)
from ...quantize.settings import MODES, SENSITIVE_SCOPES, WEIGHTS, QuantSettings, artifact_name

#: the runtimes whose int8 this module builds (their measured sensitivity is ONNX Runtime's)
RUNTIMES = ("torchscript", "onnxruntime")

_RETENTION = ("accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine")
_CENSUS = ("int8_mac_share", "op_census", "float_islands", "float_island_modules", "macs_total", "macs_int8")


# ----------------------------------------------------------------------------- public entry
def quantize_variants(model, onnx_fp32: Path, out_dir: Path, *, modes=MODES, calib_x, eval_x, eval_y,
                      metadata: dict[str, str], tolerance_pts: float = 1.0, calibration: str = "minmax",
                      weights: str = "trained", n_calib: int | None = None, ort_activation: str = "auto",
                      settings: QuantSettings | None = None, runtimes=RUNTIMES) -> list[dict]:
    """Write ``model.int8-{dynamic,static}.{ts,onnx}`` into ``out_dir``; one record per artifact
    (``runtimes``: a subset of ``RUNTIMES``, the formats the export asked for).

    Each artifact is evaluated from the saved file on ``eval_x``/``eval_y`` against the fp32
    PyTorch ``model`` on the same samples. A static variant that loses more than
    ``tolerance_pts`` accuracy points climbs the fallback ladder (:mod:`.fallback`); if no
    attempt is within the tolerance the record says ``failed-tolerance``. An exception in one
    variant gives ``status: "failed"`` with ``error``; the other variants go on. ``n_calib``
    limits the calibration samples (default: all of ``calib_x``). ``ort_activation`` ("auto" |
    "uint8" | "int8") picks the ONNX Runtime static activation type. ``settings``, when given,
    replaces every keyword knob (``modes`` .. ``ort_activation``).
    """
    if settings is None:
        settings = QuantSettings.create(modes=modes, calibration=calibration, tolerance_pts=tolerance_pts,
                                        weights=weights, n_calib=n_calib, ort_activation=ort_activation)
    runtimes = tuple(runtimes)
    if not runtimes or set(runtimes) - set(RUNTIMES):
        raise BadInput(f"int8 runtimes must be a non-empty subset of {', '.join(RUNTIMES)}, got {list(runtimes)}")
    onnx_fp32, out_dir = Path(onnx_fp32), Path(out_dir)
    if not onnx_fp32.is_file():
        raise FileNotFoundError(f"fp32 ONNX model not found: {onnx_fp32}")
    eval_x, eval_y = labelled_samples(eval_x, eval_y)
    calib = select_calibration(calib_x, settings.n_calib)
    out_dir.mkdir(parents=True, exist_ok=True)

    fp32 = copy.deepcopy(model).eval()
    ref = run_torch(fp32, eval_x)
    present = {n for n, _ in fp32.named_modules()}
    with Staging.under(out_dir, ".quantize-") as staging:
        job = QuantJob(model=fp32, onnx_fp32=onnx_fp32, out_dir=out_dir, tmp=staging.root, calib=calib,
                       eval_x=eval_x, eval_y=eval_y, ref=ref,
                       num_classes=int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1])),
                       float_macs=float_module_macs(fp32, eval_x[:1]), metadata=dict(metadata),
                       sensitive=tuple(s for s in settings.sensitive_scopes if s in present), host_isa=isa_record(),
                       staging=staging)
        work = OnnxWork()
        return [_variant(mode, runtime, job, settings, work) for mode in settings.modes
                for runtime in RUNTIMES if runtime in runtimes]


# ----------------------------------------------------------------------------- judge
def judge(built: Built, settings: QuantSettings) -> tuple[str, str | None]:
    """``(status, failure)``: random weights are not judged; trained ones against the tolerance."""
    if not settings.judged:
        return "ok", None
    return tolerance_status(built.retention["stats"], settings.tolerance_pts, kept_suffix(built.excluded))


# ----------------------------------------------------------------------------- record
def _base_record(mode: str, runtime: str, job: QuantJob, settings: QuantSettings) -> dict:
    static = mode == "static"
    return {"path": artifact_name(mode, runtime), "runtime": runtime, "precision": f"int8-{mode}",
            "sha256": None, "bytes": None, "status": None,
            "int8_mac_share": None, "op_census": None, "float_islands": None, "excluded": [],
            **{k: None for k in _RETENTION},
            "n_samples": len(job.eval_x),
            "calibration": settings.calibration if static else None,
            "n_calib": len(job.calib) if static else 0,
            "host_isa": job.host_isa, "reduce_range": settings.reduce_range,
            "weights": settings.weights,
            "tolerance": tolerance_field(settings.judged, settings.tolerance_pts)}


def _shown_retention(r: dict, settings: QuantSettings) -> dict:
    """Random weights carry no accuracy (labels are meaningless); agreement and cosine stay."""
    out = {k: r.get(k) for k in _RETENTION}
    if not settings.judged:
        out.update(accuracy=None, f1=None, accuracy_delta=None)
    out["retention"] = shown_stats(r.get("stats"), settings.judged)
    return out


def _columns(b: Built, first: Built) -> dict:
    """The attempts table's ONNX Runtime / TorchScript columns (beside the shared ones)."""
    return {"settings": b.attempt.to_dict(),
            "int8_mac_share_cost": round(first.census["int8_mac_share"] - b.census["int8_mac_share"], 6),
            "seconds": round(b.seconds, 2), "verdict": (b.retention.get("stats") or {}).get("verdict")}


def _fill(rec: dict, attempts: list[Built], final: Built, status: str, failure: str | None,
          settings: QuantSettings, fallback: dict | None = None) -> None:
    rec.update({k: final.census[k] for k in _CENSUS})
    rec.update(_shown_retention(final.retention, settings))
    rec["excluded"] = list(final.excluded)
    rec.update(final.extra)
    rec["reduce_range"] = final.attempt.reduce_range
    if rec["precision"] == "int8-static":
        rec["settings"] = final.attempt.to_dict()
        rec["calibration"] = final.attempt.calibration
    record_fallback(rec, final, attempts, fallback, _columns)
    rec["status"] = status
    if failure:
        rec["failure"] = failure
    if not settings.judged:
        rec["accuracy_note"] = RANDOM_NOTE


def _variant(mode: str, runtime: str, job: QuantJob, settings: QuantSettings, work: OnnxWork) -> dict:
    rec = _base_record(mode, runtime, job, settings)
    final = job.out_dir / rec["path"]
    t0 = time.perf_counter()
    with caught_warnings() as caught:
        try:
            def build(att: Attempt) -> Built:
                dst = job.staging.attempt_path(final.name)    # the artifact's own name
                return build_variant(mode, runtime, dst, att, job, settings, work)
            chosen, attempts, fallback = run_ladder(
                settings.first_attempt, build, tolerance_pts=settings.tolerance_pts,
                enabled=settings.judged and mode == "static" and bool(settings.fallback),
                stages=_stages(runtime, job, settings, work), stage_names=settings.fallback,
                budget_s=settings.fallback_budget_s)
            if fallback is not None and work.sensitivity is not None:
                fallback["sensitivity"] = _shown_ranking(work.sensitivity)
            Staging.publish((chosen.path, final))
            status, failure = judge(chosen, settings)
            _fill(rec, attempts, chosen, status, failure, settings, fallback)
            rec["sha256"] = sha256_file(final)
            rec["bytes"] = final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            record_failure(rec, exc, final)
    rec["build_seconds"] = round(time.perf_counter() - t0, 2)   # quantise + census + evaluation, all attempts
    lines = warning_lines(caught)
    if lines:
        rec["warnings"] = lines
    return rec


def _shown_ranking(ranking: dict, top: int = 8) -> dict:
    return {**{k: ranking[k] for k in ("base_kl", "measured", "of", "seconds", "samples")},
            "layers": [{"scope": r["scope"], "kl": round(r["kl"], 6), "gain": round(r["gain"], 6)}
                       for r in ranking["layers"][:top]]}


def _stages(runtime: str, job: QuantJob, settings: QuantSettings, work: OnnxWork):
    """The fallback stages the settings ask for, in ladder order."""
    def ranked(best: Attempt) -> list[str]:
        if work.sensitivity is None:
            work.sensitivity = rank_sensitivity(best, job, settings, work)
        return [r["scope"] for r in work.sensitivity["layers"]]

    all_stages = ladder(runtime, saturates=int8_saturates(), ranked=ranked, named_scopes=job.sensitive)
    return [st for name, st in zip(STAGES[1:], all_stages) if name in settings.fallback]


__all__ = [
    "MODES",
    "RANDOM_NOTE",
    "RUNTIMES",
    "SENSITIVE_SCOPES",
    "WEIGHTS",
    "Built",
    "QuantJob",
    "QuantSettings",
    "artifact_name",
    "build_variant",
    "judge",
    "passes",
    "int8_records",
    "quantize_variants",
]


# ----------------------------------------------------------------------------- the export's entry
def int8_records(job, runtime: str) -> list[dict]:
    """The int8 records of ``runtime`` (``torchscript`` | ``onnxruntime``) for an export job
    (:class:`drift_edge.backends.base.ExportJob`): every mode asked for, built from the job's
    validated ``model.onnx`` and calibration samples; each record's path relative to the stage,
    with its file's sha256 and size (a variant reported without a file is ``failed``)."""
    stage = Path(job.stage)
    job.say(f"  {job.arch}: {runtime} int8 ({', '.join(job.modes)}) with {len(job.calib_x)} calibration samples")
    records = quantize_variants(job.model, stage / "model.onnx", stage, modes=job.modes, calib_x=job.calib_x,
                                eval_x=job.eval_x, ort_activation=job.option("ort_activation", "auto"),
                                eval_y=job.eval_y, metadata=dict(job.metadata), weights=job.weights,
                                runtimes=[runtime])
    out = []
    for r in records:
        r = dict(r)
        p = Path(r.get("path", ""))
        if p.is_absolute():
            p = p.relative_to(stage.resolve()) if p.is_relative_to(stage.resolve()) else p.relative_to(stage)
        r["path"] = p.as_posix()
        f = stage / p
        if f.is_file():
            r["sha256"], r["bytes"] = r.get("sha256") or sha256_file(f), r.get("bytes") or f.stat().st_size
        elif r.get("status", "ok") == "ok":
            r["status"], r["error"] = "failed", f"quantiser reported {p} but wrote no file"
        out.append(r)
    return out
