"""ONE int8-static ``.pte`` from explicit settings: ``torch.export`` -> ``prepare_pt2e`` with
ExecuTorch's ``XNNPACKQuantizer`` (int8 per-tensor affine activations, int8 per-channel symmetric
weights: ``get_symmetric_quantization_config(is_per_channel=True)``) -> calibration on the given
samples -> ``convert_pt2e`` -> ``torch.export`` again -> lowered to XNNPACK like the fp32 file
(:mod:`.export`). Which settings to try, and which build to keep, is the shared fallback ladder's
business (``drift_edge.backends.executorch.int8``), not this module's.

Scopes kept in float (``Int8Settings.excluded``, and always the ratio/normalisation front end,
as every runtime's int8 does) are left unannotated through the quantizer's filter function
(``set_module_name`` takes no ``None`` in this quantizer); their float ops are still delegated to
XNNPACK where it supports them.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from ..calibration import FLOAT_FRONTEND  # noqa: F401 - the ratio/normalisation front end, kept in float
QUANTIZER = "executorch XNNPACKQuantizer (PT2E, torchao prepare_pt2e/convert_pt2e), per-channel symmetric"
OBSERVERS = {"minmax": "MinMaxObserver", "percentile": "HistogramObserver", "histogram": "HistogramObserver",
             "moving-average": "MovingAverageMinMaxObserver"}


@dataclass(frozen=True)
class Int8Settings:
    """What one build is: the activation observer (``minmax``, ``percentile``/``histogram``: a
    histogram L2 range search, ``moving-average``), module scopes kept in float, and whether the
    front end is float (always, unless a caller says otherwise)."""
    calibration: str = "minmax"
    excluded: tuple[str, ...] = ()
    float_frontend: bool = True

    @property
    def observer(self) -> str:
        if self.calibration not in OBSERVERS:
            raise ValueError(f"calibration {self.calibration!r}: one of {', '.join(OBSERVERS)}")
        return OBSERVERS[self.calibration]

    @property
    def float_scopes(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*(FLOAT_FRONTEND if self.float_frontend else ()), *self.excluded)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["excluded"] = list(self.excluded)
        d["observer"] = self.observer
        return d


def xnnpack_quantizer(settings: Int8Settings):
    """The quantizer of ``settings`` (see the module docstring)."""
    import dataclasses

    import torchao.quantization.pt2e as obs
    from executorch.backends.xnnpack.quantizer.xnnpack_quantizer import (
        XNNPACKQuantizer,
        get_symmetric_quantization_config,
    )
    from torchao.quantization.pt2e.quantizer.utils import get_module_name_filter

    cfg = get_symmetric_quantization_config(is_per_channel=True)
    ctr = getattr(obs, settings.observer).with_args(eps=2 ** -12)
    act = dataclasses.replace(cfg.input_activation, observer_or_fake_quant_ctr=ctr)
    cfg = dataclasses.replace(cfg, input_activation=act,
                              output_activation=act if cfg.output_activation is not None else None)
    q = XNNPACKQuantizer().set_global(cfg)
    scopes = [get_module_name_filter(s) for s in settings.float_scopes]
    if scopes:
        q.set_filter_function(lambda n: not any(f(n) for f in scopes))
    return q


def quantize(model, calib: np.ndarray, settings: Int8Settings):
    """``(converted GraphModule, seconds)``: the PT2E graph of ``model`` calibrated on ``calib``
    (one sample per call: the program is exported at batch 1, as deployed)."""
    import torch
    from torchao.quantization.pt2e.quantize_pt2e import convert_pt2e, prepare_pt2e

    from .export import export_program
    t0 = time.perf_counter()
    ep = export_program(model, torch.from_numpy(np.ascontiguousarray(calib[:1], dtype=np.float32)))
    prepared = prepare_pt2e(ep.module(), xnnpack_quantizer(settings))
    with torch.no_grad():
        for i in range(len(calib)):
            prepared(torch.from_numpy(np.ascontiguousarray(calib[i:i + 1], dtype=np.float32)))
    return convert_pt2e(prepared), time.perf_counter() - t0


def build_int8_pte(model, path, metadata_json: str, calib: np.ndarray, settings: Int8Settings) -> dict:
    """Quantise ``model`` with ``settings``, lower it to XNNPACK and write ``path`` (atomically).
    Returns the build's record fields: settings, timings, the XNNPACK census and
    ``int8_mac_share`` (:mod:`.census`). Raises where no conv/linear came out int8 (a float model
    must never pass for an int8 one)."""
    import torch

    from .census import int8_macs
    from .export import build_pte, export_program
    converted, quantize_s = quantize(model, calib, settings)
    ep = export_program(converted, torch.from_numpy(np.ascontiguousarray(calib[:1], dtype=np.float32)))
    q, total, floats = int8_macs(ep.graph_module)
    if total and q == 0:
        raise RuntimeError(f"{path}: no convolution or linear layer was quantised (of {total:,} multiply-adds); "
                           "the .pte would run in float")
    rec = build_pte(ep, path, metadata_json, total)
    portable = rec["xnnpack"]["macs_portable"]
    rec.update(quantizer=QUANTIZER, settings=settings.to_dict(), excluded=list(settings.excluded),
               float_frontend=list(FLOAT_FRONTEND) if settings.float_frontend else [],
               activation_dtype="int8 per-tensor affine", weight_dtype="int8 per-channel symmetric",
               observer=settings.observer, n_calib=int(len(calib)), quantize_s=round(quantize_s, 3),
               macs_total=int(total), macs_int8=int(q), float_islands=floats,
               int8_mac_share=(max(0, q - portable) / total) if total else 0.0)
    return rec
