"""int8-static ExecuTorch ``.pte`` through the one ladder (:mod:`.ladder`).

Each attempt is ONE build from explicit settings (:func:`drift_edge.backends.executorch.quantize.
build_int8_pte`: PT2E with the XNNPACK quantizer, lowered to XNNPACK), written in a folder of its
own and judged from the file through the session that deploys it (``file_session``) on the
held-out samples, against the fp32 PyTorch model. With trained weights, a first build that loses
more than the tolerance climbs the stages this runtime has (:func:`drift_edge.quantize.fallback.
ladder`): ``calibration`` (a histogram L2 range search, moving-average MinMax: the same graph, no
loss of int8 coverage) and ``named-scopes`` (``SENSITIVE_SCOPES`` kept in float); the first
attempt within the tolerance is kept, else the smallest drop, and judged by ``tolerance_status``,
the rule of every runtime. A host without ExecuTorch, torchao or the XNNPACK quantizer gets
``status: "skipped"`` with its reason.
"""
from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np

from ..calibration import labelled_samples, select_calibration
from ...records import tolerance_field
from ...errors import storage_error
from ...fileio import sha256_file
from ...hostinfo import isa_record
from ...warninglines import caught_warnings, warning_lines
from ...quantize.fallback import Attempt, ladder
from ...quantize.ladder import Built, Staging, record_failure, record_kept, run_ladder
from ...quantize.settings import SENSITIVE_SCOPES, check_weights

__all__ = ["ARTIFACT_NAME", "executorch_static_variant", "settings_of"]

ARTIFACT_NAME = "model.int8-static.pte"
STAGES = ("calibration", "named-scopes")


def settings_of(attempt: Attempt):
    """The build settings of a fallback :class:`~drift_edge.quantize.fallback.Attempt`."""
    from .quantize import Int8Settings
    cal = "moving-average" if attempt.moving_average else attempt.calibration
    return Int8Settings(calibration=cal, excluded=tuple(attempt.excluded))


def _embedded(metadata: dict, settings, weights: str, n_calib: int) -> dict:
    from .availability import executorch_version
    from .quantize import QUANTIZER
    q = {"precision": "int8-static", "runtime": "executorch", "engine": QUANTIZER, "host_isa": isa_record(),
         "weights": weights, **settings.to_dict(), "n_calib": int(n_calib), "executorch": executorch_version(),
         "activation_dtype": "int8 per-tensor affine", "weight_dtype": "int8 per-channel symmetric"}
    return {**metadata, "precision": "int8-static", "quantization": q}


def _base_record(calib, eval_x, weights, tolerance_pts) -> dict:
    import torch

    from .availability import executorch_version
    return {"path": ARTIFACT_NAME, "runtime": "executorch", "precision": "int8-static", "sha256": None, "bytes": None,
            "status": None, "int8_mac_share": None, "float_islands": None, "excluded": [],
            "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None, "logit_cosine": None,
            "n_samples": len(eval_x), "calibration": "minmax", "n_calib": len(calib), "host_isa": isa_record(),
            "weights": weights,
            "tolerance": tolerance_field(weights == "trained", tolerance_pts),
            "engine": "ExecuTorch PT2E XNNPACKQuantizer + XNNPACK delegate",
            "versions": {"torch": torch.__version__, "executorch": executorch_version()}}


def _columns(b: Built, first: Built) -> dict:
    """The attempts table's ExecuTorch columns (beside the shared ones)."""
    return {"observer": b.census.get("observer"), "lower_s": b.census.get("lower_s")}


def executorch_static_variant(model, out_dir, *, calib_x: np.ndarray, eval_x: np.ndarray, eval_y: np.ndarray,
                              metadata: dict, tolerance_pts: float = 1.0, weights: str = "trained",
                              n_calib: int | None = None) -> dict:
    """Write ``out_dir/model.int8-static.pte``; return its record (shaped like the PT2E one:
    retention, census, ``attempts`` and ``fallback`` where the ladder was climbed)."""
    from ...batching import run_batched
    from ..base import torch_call
    from . import availability
    from .quantize import build_int8_pte
    from .session import file_session
    from ...retention import retention
    check_weights(weights)
    eval_x, eval_y = labelled_samples(eval_x, eval_y)
    calib = select_calibration(calib_x, n_calib)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / ARTIFACT_NAME
    rec = _base_record(calib, eval_x, weights, tolerance_pts)
    ok, why = availability.quantizer_available()
    if not ok:
        rec.update(status="skipped", reason=why, n_calib=0)
        return rec
    fp32 = copy.deepcopy(model).eval()
    ref = run_batched(torch_call(fp32, None), eval_x)
    num_classes = int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1]))
    present = {n for n, _ in fp32.named_modules()}
    sensitive = tuple(s for s in SENSITIVE_SCOPES if s in present)
    judged = weights == "trained"
    t0 = time.perf_counter()
    with caught_warnings() as caught, Staging.under(out_dir, ".executorch-int8-") as staging:
        try:
            def build(att: Attempt) -> Built:
                dst = staging.attempt_path(ARTIFACT_NAME)
                settings = settings_of(att)
                embedded = _embedded(metadata, settings, weights, len(calib))
                out = build_int8_pte(fp32, dst, json.dumps(embedded, sort_keys=True), calib, settings)
                session = file_session(dst)
                if json.loads(session.info["embedded_metadata"]).get("precision") != "int8-static":
                    raise RuntimeError(f"{dst.name}: embedded metadata missing after save")
                t1 = time.perf_counter()
                logits = run_batched(session.run, eval_x)
                ran = {"eval_s": round(time.perf_counter() - t1, 3),
                       "threads_in_force": session.info.get("threads_in_force")}
                return Built(excluded=list(att.excluded), census=out, attempt=att, path=dst, extra=ran,
                             retention=retention(ref, logits, eval_y, num_classes, tolerance_pts=tolerance_pts))

            # the stages this runtime has (drift_edge.quantize.fallback): other ranges, then named scopes
            stages = ladder("executorch", saturates=False, ranked=lambda best: [], named_scopes=sensitive)
            chosen, builds, fallback = run_ladder(Attempt(), build, tolerance_pts=tolerance_pts, enabled=judged,
                                                  stages=[stages[0], stages[-1]], stage_names=list(STAGES))
            Staging.publish((chosen.path, final))
            record_kept(rec, chosen, builds, fallback, judged=judged, tolerance_pts=tolerance_pts, columns=_columns)
            rec["calibration"] = chosen.attempt.calibration_key
            rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            first_line = str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ""
            final.unlink(missing_ok=True)
            record_failure(rec, exc, final, f"{type(exc).__name__}: {first_line}")
    rec["total_s"] = round(time.perf_counter() - t0, 3)
    lines = warning_lines(caught)
    if lines:
        rec["warnings"] = lines
    return rec
