"""``nncf_int8``: the OpenVINO int8-static IR of an export, along the one ladder (:mod:`.ladder`).

Each attempt is built by the backend (:func:`drift_edge.backends.openvino.quantize.build_int8_ir`:
plain NNCF, or NNCF's accuracy control) in a folder of its own, compiled with the precision of
the non-quantised layers, and measured by the caller's ``evaluate`` (the export's parity figures
and retention of a reduced precision). The stages this runtime has: NNCF's own accuracy control
on the validation split, then the named sensitive scopes kept in float through plain NNCF
(``ignored_scope``); the first attempt within the tolerance is kept, else the smallest drop.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from .availability import RUNTIME, nncf_available
from .census import int8_mac_share
from .compiled import Unsupported, bf16_supported, compile_ir
from .ir import IR_NAMES, bin_path
from .quantize import NNCFSettings, build_int8_ir, ops_in_scopes
from ...errors import BadInput
from ...hostinfo import isa_record
from ...quantize.fallback import Attempt, ladder
from ...quantize.ladder import Built, Staging, record_fallback, run_ladder
from ...quantize.settings import SENSITIVE_SCOPES

#: OpenVINO's stage of the fallback ladder (drift_edge.quantize.fallback): NNCF's own accuracy
#: control, which returns the layers it ranks most harmful to float on the validation split
ACCURACY_CONTROL = "accuracy-control"

__all__ = ["ACCURACY_CONTROL", "nncf_int8"]


def _columns(b: Built, first: Built) -> dict:
    """The attempts table's OpenVINO columns (beside the shared ones), as NNCF's record has them."""
    return {"engine": b.extra["nncf"]["engine"], "seconds": round(b.seconds, 2), "status": b.extra.get("status")}


def nncf_int8(rec: dict, fp32_model, calib_x, settings: NNCFSettings | None, float_precision: str,
              accuracy_aware: bool, control: tuple[np.ndarray, np.ndarray], job,
              evaluate: Callable[[dict, Path, object], dict]) -> dict:
    """The record of ``model.int8-static.xml`` (``rec``: its base). ``job``
    (:class:`.build.OvJob`): ``out_dir``,
    ``metadata``, ``weights``, ``ver`` (OpenVINO versions), ``threads``, ``trained``,
    ``tolerance_pts``. ``evaluate(rec, xml, compiled) -> rec``: the measured record of one
    attempt (parity figures, retention, status)."""
    ok, reason = nncf_available()
    if not ok:
        raise Unsupported(reason)
    if calib_x is None:
        raise BadInput("int8-static needs calibration samples (calib_x)")
    if float_precision not in ("f32", "bf16"):
        raise BadInput(f"int8_float_precision must be f32 or bf16, got {float_precision!r}")
    if float_precision == "bf16" and not bf16_supported()[0]:
        float_precision = "f32"
    settings = settings or NNCFSettings()
    final = job.out_dir / IR_NAMES["int8-static"]
    cx, cy = control

    def metadata_of(info: dict) -> dict:
        return {**job.metadata, "precision": "int8-static", "host_isa": isa_record(),
                "openvino": {"version": job.ver.get("openvino"), "inference_precision": float_precision},
                "quantization": {"precision": "int8-static", "runtime": RUNTIME, "engine": info["engine"],
                                 "nncf_version": info["nncf_version"], "settings": info["settings"],
                                 "n_calib": info["n_calib"], "weights": job.weights,
                                 "ignored_ops": info["ignored_ops"]}}

    with Staging.under(job.out_dir, ".ov-int8-") as staging:   # one folder per attempt, the kept one moved
        def build(att: Attempt) -> Built:
            t0 = time.perf_counter()
            xml = staging.attempt_path(final.name)
            s = replace(settings, excluded_scopes=list(dict.fromkeys((*settings.excluded_scopes, *att.excluded))))
            qmodel, info = build_int8_ir(fp32_model, calib_x, s, xml, metadata_of,
                                         control=(cx, cy) if att.stage == ACCURACY_CONTROL else None,
                                         max_drop_pts=job.tolerance_pts)
            c = compile_ir(xml, threads=job.threads, precision="int8-static")
            r = evaluate(dict(rec), xml, c)
            r.update(int8_mac_share(c.compiled_model, qmodel))
            r["nncf"] = {k: info[k] for k in ("engine", "nncf_version", "settings", "n_calib", "ignored_ops",
                                              "fake_quantize", "seconds", "max_drop_pts", "n_validation")
                         if k in info}
            r["n_calib"] = info["n_calib"]
            r["calibration"] = "nncf (min-max activations, per-channel weights)"
            r["int8_float_precision"] = float_precision
            r["excluded"] = list(s.excluded_scopes)
            # the attempt's record holds its census, its retention and the rest, as it is recorded
            return Built(excluded=list(s.excluded_scopes), census=r, retention=r, extra=r, attempt=att, path=xml,
                         seconds=time.perf_counter() - t0)

        def accuracy_control(best: Attempt) -> list[Attempt]:
            return [best.but(f"NNCF accuracy control on {len(cy)} validation samples", ACCURACY_CONTROL)]

        # then the named scopes in float through plain NNCF (ignored_scope), as every runtime's last stage
        present = tuple(sc for sc in SENSITIVE_SCOPES if ops_in_scopes(fp32_model, [sc]))
        named_scopes = ladder(RUNTIME, saturates=False, ranked=lambda best: [], named_scopes=present)[-1]
        chosen, builds, fallback = run_ladder(Attempt(), build, tolerance_pts=job.tolerance_pts,
                                              enabled=job.trained and accuracy_aware,
                                              stages=[accuracy_control, named_scopes],
                                              stage_names=[ACCURACY_CONTROL, "named-scopes"])
        Staging.publish((chosen.path, final), (bin_path(chosen.path), bin_path(final)))
    r = chosen.extra
    record_fallback(r, chosen, builds, fallback, _columns)
    r.update({"host_isa": isa_record()})
    return r
