"""PyTorch int8: dynamic (``nn.Linear`` only) and FX graph-mode static (x86 backend), both
saved as TorchScript with the metadata in ``_extra_files['drift_edge.json']``.

FX symbolic tracing cannot run the models' ``check_input`` (``if x.dim() != 4`` on a Proxy is
data-dependent control flow; the models only skip it for jit/onnx/dynamo) nor the optional
``return_diff`` branch of DRIFT. ``fx_traceable`` therefore swaps the class of a *copy* for a
subclass whose ``check_input`` is a no-op and whose ``forward`` takes the input only; module
names (``enc_r.stem.0``, ``diff``, ``head.0``) stay those of the original model. The ratio and
normalisation front-end (``norm_raw``, ``ratios``, ``norm_ratio``) is kept in float: 8-bit
reflectance in front of a division would amplify quantisation error at dark pixels.
"""
from __future__ import annotations

import copy
import io
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..fileio import atomic_write_bytes
from .calibration import batches, check_method

FLOAT_FRONTEND = ("norm_raw", "ratios", "norm_ratio")
EXTRA_FILE = "drift_edge.json"


def fx_traceable(model: nn.Module) -> nn.Module:
    """A deep copy of ``model`` that torch.fx can trace (see module docstring)."""
    m = copy.deepcopy(model).eval()
    cls = type(m)

    def forward(self, x):
        return cls.forward(self, x)

    def check_input(self, x):  # validated before quantisation; no data-dependent branch in FX
        return None

    sub = type(f"_FX{cls.__name__}", (cls,), {"forward": forward, "check_input": check_input,
                                               "__module__": __name__})
    m.__class__ = sub
    return m


def torch_dynamic(model: nn.Module) -> nn.Module:
    from torch.ao.quantization import quantize_dynamic
    return quantize_dynamic(copy.deepcopy(model).eval(), {nn.Linear}, dtype=torch.qint8)


def static_qconfig(calibration: str, reduce_range: bool):
    """x86 backend: quint8 activations (per-tensor), qint8 per-channel symmetric weights.
    minmax -> MinMaxObserver; percentile/entropy -> HistogramObserver (its L2 range search,
    the x86 default; torch.ao has no percentile/entropy observer)."""
    from torch.ao.quantization import QConfig, default_per_channel_weight_observer
    from torch.ao.quantization.observer import HistogramObserver, MinMaxObserver
    obs = MinMaxObserver if check_method(calibration) == "minmax" else HistogramObserver
    return QConfig(activation=obs.with_args(reduce_range=reduce_range), weight=default_per_channel_weight_observer), obs.__name__


def torch_static(model: nn.Module, calib_x: np.ndarray, *, calibration: str = "minmax",
                 reduce_range: bool = False, exclude_modules=(), batch_size: int = 16) -> tuple[nn.Module, str]:
    """FX graph mode: prepare_fx (fuses Conv+BN(+ReLU)), calibrate, convert_fx.
    ``exclude_modules`` are kept in float via ``qconfig_mapping.set_module_name(name, None)``."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx
    qconfig, observer = static_qconfig(calibration, reduce_range)
    mapping = get_default_qconfig_mapping("x86").set_global(qconfig)
    names = dict(model.named_modules())
    for name in (*FLOAT_FRONTEND, *exclude_modules):
        if name in names:
            mapping.set_module_name(name, None)
    m = fx_traceable(model)
    example = (torch.from_numpy(np.ascontiguousarray(calib_x[:2], dtype=np.float32)),)
    prev = torch.backends.quantized.engine
    torch.backends.quantized.engine = "x86"
    try:
        prepared = prepare_fx(m, mapping, example)
        with torch.no_grad():
            for b in batches(calib_x, batch_size):
                prepared(torch.from_numpy(np.ascontiguousarray(b, dtype=np.float32)))
        return convert_fx(prepared), observer
    finally:
        torch.backends.quantized.engine = prev


def save_torchscript(qmodel: nn.Module, example: np.ndarray, final: Path, metadata: dict) -> Path:
    """``torch.jit.trace`` then save with ``_extra_files``, atomically."""
    x = torch.from_numpy(np.ascontiguousarray(example[:2], dtype=np.float32))
    with torch.no_grad():
        ts = torch.jit.trace(qmodel, (x,), check_trace=False)
    buf = io.BytesIO()
    torch.jit.save(ts, buf, _extra_files={EXTRA_FILE: json.dumps(metadata, sort_keys=True)})
    atomic_write_bytes(final, buf.getvalue())
    return final


def load_torchscript(path: Path) -> tuple[torch.jit.ScriptModule, dict]:
    extra = {EXTRA_FILE: ""}
    m = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    raw = extra[EXTRA_FILE]
    return m.eval(), (json.loads(raw) if raw else {})


def run_torch(module, x: np.ndarray, *, batch_size: int = 64) -> np.ndarray:
    outs = []
    prev = torch.backends.quantized.engine
    torch.backends.quantized.engine = "x86"
    try:
        with torch.no_grad():
            for b in batches(x, batch_size):
                out = module(torch.from_numpy(np.ascontiguousarray(b, dtype=np.float32)))
                outs.append(out.detach().float().numpy())
    finally:
        torch.backends.quantized.engine = prev
    return np.concatenate(outs, 0)
