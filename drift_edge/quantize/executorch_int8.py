"""int8-static ExecuTorch ``.pte`` through the shared accuracy-aware fallback.

Each attempt is ONE build from explicit settings (:func:`drift_edge.backends.executorch.quantize.
build_int8_pte`: PT2E with the XNNPACK quantizer, lowered to XNNPACK), written in a folder of its
own and judged from the file through the session that deploys it (``file_session``) on the
held-out samples, against the fp32 PyTorch model. With trained weights, a first build that loses
more than the tolerance climbs :func:`drift_edge.quantize.fallback.climb` with the stages this
runtime has: ``calibration`` (a histogram L2 range search, moving-average MinMax: the same graph,
no loss of int8 coverage) and ``named-scopes`` (``variants.SENSITIVE_SCOPES`` kept in float); the
first attempt within the tolerance is kept, else the smallest drop, and judged by
``variants.tolerance_status``, the rule of every runtime (``passes`` decides the climb). A host
without ExecuTorch, torchao or the XNNPACK quantizer gets ``status: "skipped"`` with its reason.
"""
from __future__ import annotations

import copy
import shutil
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BadInput, storage_error
from ..fileio import sha256_file
from ..hostinfo import isa_record
from ..warninglines import warning_lines

__all__ = ["ARTIFACT_NAME", "executorch_static_variant", "settings_of"]

ARTIFACT_NAME = "model.int8-static.pte"
RANDOM_NOTE = "random weights: retention not meaningful"
STAGES = ("calibration", "named-scopes")


def settings_of(attempt):
    """The build settings of a fallback :class:`~drift_edge.quantize.fallback.Attempt`."""
    from ..backends.executorch.quantize import Int8Settings
    cal = "moving-average" if attempt.moving_average else attempt.calibration
    return Int8Settings(calibration=cal, excluded=tuple(attempt.excluded))


def _embedded(metadata: dict, settings, weights: str, n_calib: int) -> dict:
    from ..backends.executorch.availability import executorch_version
    from ..backends.executorch.quantize import QUANTIZER
    q = {"precision": "int8-static", "runtime": "executorch", "engine": QUANTIZER, "host_isa": isa_record(),
         "weights": weights, **settings.to_dict(), "n_calib": int(n_calib), "executorch": executorch_version(),
         "activation_dtype": "int8 per-tensor affine", "weight_dtype": "int8 per-channel symmetric"}
    return {**metadata, "precision": "int8-static", "quantization": q}


@dataclass
class _Built:
    attempt: object
    result: dict
    path: Path


def _build_and_eval(model, dst: Path, attempt, *, calib, eval_x, eval_y, ref, num_classes, metadata, weights,
                    tolerance_pts) -> dict:
    import json

    from ..backends.base import run_batched
    from ..backends.executorch.quantize import build_int8_pte
    from ..backends.executorch.session import file_session
    from ..retention import retention
    settings = settings_of(attempt)
    embedded = _embedded(metadata, settings, weights, len(calib))
    out = build_int8_pte(model, dst, json.dumps(embedded, sort_keys=True), calib, settings)
    session = file_session(dst)
    if json.loads(session.info["embedded_metadata"]).get("precision") != "int8-static":
        raise RuntimeError(f"{dst.name}: embedded metadata missing after save")
    t0 = time.perf_counter()
    logits = run_batched(session.run, eval_x)
    out["eval_s"] = round(time.perf_counter() - t0, 3)
    out["threads_in_force"] = session.info.get("threads_in_force")
    out.update(retention(ref, logits, eval_y, num_classes, tolerance_pts=tolerance_pts))
    return out


def _base_record(calib, eval_x, weights, tolerance_pts) -> dict:
    import torch

    from ..backends.executorch.availability import executorch_version
    return {"path": ARTIFACT_NAME, "runtime": "executorch", "precision": "int8-static", "sha256": None, "bytes": None,
            "status": None, "int8_mac_share": None, "float_islands": None, "excluded": [],
            "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None, "logit_cosine": None,
            "n_samples": len(eval_x), "calibration": "minmax", "n_calib": len(calib), "host_isa": isa_record(),
            "weights": weights,
            "tolerance": ({"max_accuracy_drop_pts": float(tolerance_pts)} if weights == "trained" else "not-applied"),
            "engine": "ExecuTorch PT2E XNNPACKQuantizer + XNNPACK delegate",
            "versions": {"torch": torch.__version__, "executorch": executorch_version()}}


def executorch_static_variant(model, out_dir, *, calib_x: np.ndarray, eval_x: np.ndarray, eval_y: np.ndarray,
                              metadata: dict, tolerance_pts: float = 1.0, weights: str = "trained",
                              n_calib: int | None = None) -> dict:
    """Write ``out_dir/model.int8-static.pte``; return its record (shaped like the PT2E one:
    retention, census, ``attempts`` and ``fallback`` where the ladder was climbed)."""
    from ..backends.base import run_batched, torch_call
    from ..backends.executorch import availability
    from ..backends.calibration import labelled_samples, select_calibration
    from .fallback import Attempt, climb, ladder
    from .variants import SENSITIVE_SCOPES, WEIGHTS, passes, shown_stats, tolerance_status
    if weights not in WEIGHTS:
        raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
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
    sensitive = [s for s in SENSITIVE_SCOPES if s in present]
    kw = {"calib": calib, "eval_x": eval_x, "eval_y": eval_y, "ref": ref, "num_classes": num_classes,
          "metadata": dict(metadata), "weights": weights, "tolerance_pts": tolerance_pts}
    judged = weights == "trained"
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=".executorch-int8-", dir=out_dir))   # one folder per attempt
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            def build(att) -> _Built:
                dst = Path(tempfile.mkdtemp(dir=tmp)) / ARTIFACT_NAME
                return _Built(att, _build_and_eval(fp32, dst, att, **kw), dst)

            def drop(b: _Built) -> float:
                return -100.0 * float(b.result["accuracy_delta"])

            def within(b: _Built) -> bool:
                return passes(b.result["accuracy_delta"], tolerance_pts)

            first = build(Attempt())
            chosen, builds, why_kept = first, [first], None
            if judged and not within(first):
                # the shared ladder, the stages this runtime has (module docstring)
                stages = ladder("executorch", saturates=False, ranked=lambda best: [], named_scopes=tuple(sensitive))
                chosen, builds, why_kept = climb(first, build, within, drop, [stages[0], stages[-1]])
            shutil.copyfile(chosen.path, final)
            result = dict(chosen.result)
            result["retention"] = shown_stats(result.pop("stats", None), judged)
            rec.update({k: v for k, v in result.items() if k != "n_samples"})
            rec["calibration"] = chosen.attempt.calibration_key
            if len(builds) > 1:
                rec["attempts"] = [{"label": b.attempt.label, "stage": b.attempt.stage,
                                    **{k: b.result[k] for k in ("excluded", "accuracy", "accuracy_delta",
                                                                "top1_agreement", "int8_mac_share", "lower_s")},
                                    "observer": b.result["observer"], "drop_pts": round(drop(b), 4),
                                    "bought_back_pts": round(drop(first) - drop(b), 4)} for b in builds]
                rec["fallback"] = {"why": why_kept, "chosen": chosen.attempt.label, "n_attempts": len(builds),
                                   "stages": list(STAGES),
                                   "selection": "judged on the held-out samples this record reports; the attempts "
                                                "are tried cheapest first and the first within the tolerance is kept"}
            if not judged:
                rec.update(status="ok", accuracy_note=RANDOM_NOTE, accuracy=None, f1=None, accuracy_delta=None)
                for a in rec.get("attempts", []):
                    a.update(accuracy=None, accuracy_delta=None)
            else:
                kept = (" after keeping " + ", ".join(result["excluded"]) + " in float") if result["excluded"] else ""
                rec["status"], failure = tolerance_status(result["retention"], tolerance_pts, kept)
                if failure:
                    rec["failure"] = failure
            rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:
                raise
            rec["status"] = "failed"
            msg = str(exc).strip()
            rec["error"] = f"{type(exc).__name__}: {msg.splitlines()[0][:300] if msg else ''}"
            rec["traceback"] = traceback.format_exc(limit=6)
            final.unlink(missing_ok=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    rec["total_s"] = round(time.perf_counter() - t0, 3)
    lines = warning_lines(caught)
    if lines:
        rec["warnings"] = lines
    return rec
