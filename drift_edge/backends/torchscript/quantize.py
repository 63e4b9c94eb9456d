"""PyTorch int8: dynamic (``nn.Linear`` only) and FX graph-mode static (x86 backend), both
saved as TorchScript with the metadata in ``_extra_files['drift_edge.json']``; one build from
explicit settings (observer, ``reduce_range``, moving average, modules kept in float).

FX symbolic tracing cannot run the models' ``check_input`` (``if x.dim() != 4`` on a Proxy is
data-dependent control flow; the models only skip it for jit/onnx/dynamo) nor the optional
``return_diff`` branch of DRIFT. ``fx_traceable`` therefore swaps the class of a *copy* for a
subclass whose ``check_input`` is a no-op and whose ``forward`` takes the input only; module
names (``enc_r.stem.0``, ``diff``, ``head.0``) stay those of the original model. The ratio and
normalisation front-end (``norm_raw``, ``ratios``, ``norm_ratio``) is kept in float: 8-bit
reflectance in front of a division would amplify quantisation error at dark pixels.

Concatenations of separately quantised tensors are kept in float too. torch.ao gives
``torch.cat`` the observer of its *first* input, so DRIFT's descriptor
``[GAP(F_X), GAP(F_R), GAP(F_delta)]`` was requantised to the scale of ``GAP(F_X)``, clipping
the other two (run-time warning "All inputs of this cat operator must share the same
quantization parameters"). ``torch_static`` keeps the module that consumes such a cat in float
(``head.0`` for DRIFT and concat-fusion: < 0.1 % of the MACs) and, after conversion, has the cat
dequantize each input with its own scale; the rest of the head is int8 again.
"""
from __future__ import annotations

import copy
import io
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ...fileio import atomic_write_bytes
from ...quantize.settings import check_method
from ..calibration import FLOAT_FRONTEND, batches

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


def static_qconfig(calibration: str, reduce_range: bool, moving_average: bool = False):
    """x86 backend: quint8 activations (per-tensor), qint8 per-channel symmetric weights.
    minmax -> MinMaxObserver (MovingAverageMinMaxObserver with ``moving_average``);
    percentile/entropy -> HistogramObserver (its L2 range search, the x86 default; torch.ao has no
    percentile/entropy observer)."""
    from torch.ao.quantization import QConfig, default_per_channel_weight_observer
    from torch.ao.quantization.observer import HistogramObserver, MinMaxObserver, MovingAverageMinMaxObserver
    if check_method(calibration) == "minmax":
        obs = MovingAverageMinMaxObserver if moving_average else MinMaxObserver
    else:
        obs = HistogramObserver
    return QConfig(activation=obs.with_args(reduce_range=reduce_range), weight=default_per_channel_weight_observer), obs.__name__


def cat_consumers(traceable: nn.Module) -> list[str]:
    """Names of the modules that consume a ``torch.cat`` of two or more tensors (FX trace)."""
    import torch.fx
    graph = torch.fx.symbolic_trace(traceable).graph
    names: list[str] = []
    for node in graph.nodes:
        if node.op == "call_function" and node.target is torch.cat and len(node.args[0]) > 1:
            names += [u.target for u in node.users if u.op == "call_module" and u.target not in names]
    return names


def float_cat_inputs(gm: torch.fx.GraphModule) -> int:
    """Make every ``torch.cat`` of a converted model whose result is only dequantized (its
    consumer is float) dequantize its inputs first, each with its own scale, so the concatenation
    runs in float; returns how many cats were changed."""
    changed = 0
    for node in list(gm.graph.nodes):
        if (node.op == "call_function" and node.target is torch.cat and node.users
                and all(u.op == "call_method" and u.target == "dequantize" for u in node.users)):
            with gm.graph.inserting_before(node):
                inputs = [gm.graph.call_method("dequantize", (t,)) for t in node.args[0]]
            node.args = (inputs, *node.args[1:])
            changed += 1
    if changed:
        gm.graph.lint()
        gm.recompile()
    return changed


def torch_static(model: nn.Module, calib_x: np.ndarray, *, calibration: str = "minmax",
                 reduce_range: bool = False, exclude_modules=(), batch_size: int = 16,
                 moving_average: bool = False) -> tuple[nn.Module, str]:
    """FX graph mode: prepare_fx (fuses Conv+BN(+ReLU)), calibrate, convert_fx.
    ``exclude_modules``, the float front-end and the consumers of a concatenation (module
    docstring) are kept in float via ``qconfig_mapping.set_module_name(name, None)``."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx
    qconfig, observer = static_qconfig(calibration, reduce_range, moving_average)
    mapping = get_default_qconfig_mapping("x86").set_global(qconfig)
    names = dict(model.named_modules())
    m = fx_traceable(model)
    for name in (*FLOAT_FRONTEND, *exclude_modules, *cat_consumers(m)):
        if name in names:
            mapping.set_module_name(name, None)
    example = (torch.from_numpy(np.ascontiguousarray(calib_x[:2], dtype=np.float32)),)
    prev = torch.backends.quantized.engine
    torch.backends.quantized.engine = "x86"
    try:
        prepared = prepare_fx(m, mapping, example)
        with torch.no_grad():
            for b in batches(calib_x, batch_size):
                prepared(torch.from_numpy(np.ascontiguousarray(b, dtype=np.float32)))
        converted = convert_fx(prepared)
        float_cat_inputs(converted)
        return converted, observer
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
