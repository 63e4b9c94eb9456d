"""int8-static through PT2E (``torchao.quantization.pt2e``) compiled into an AOTInductor ``.pt2``:
one build from explicit settings (observer, ``reduce_range``, modules kept in float), its census
and its lowering checks; what it is judged on, and the fallback, are decided above.

``torch.export`` -> ``prepare_pt2e`` with torchao's ``X86InductorQuantizer`` -> calibration on
real samples -> ``convert_pt2e`` -> ``torch.export`` again -> AOTInductor package with
``freezing`` on (:mod:`.export`; freezing is what lets inductor fuse the
quantize/dequantize patterns into oneDNN ``qconv``/``qlinear``). Activations uint8 per-tensor
affine (``reduce_range`` on hosts without VNNI), weights int8 per-channel symmetric, as the x86
FX path in :mod:`drift_edge.backends.torchscript.quantize`. The ratio/normalisation front end
(``drift_edge.backends.calibration.FLOAT_FRONTEND``) is always float, and so are the modules a
build is asked to keep in float (``set_module_name_qconfig(name, None)``).

Coverage is stated twice: ``int8_mac_share`` from the converted graph (a conv/linear counts as int8
when its activation comes from ``dequantize_per_tensor`` and its weight from
``dequantize_per_channel``; MACs per module from forward hooks on the float model), and
``compiled_ops`` from the package's generated wrapper (``_qconv*``/``_qlinear*`` calls are oneDNN
int8); a package where no int8 op was lowered is an error, never a silent float model.

The x86 quantizer gives every input of a ``cat`` one shared observer (``SharedQuantizationSpec``),
so the TorchScript path's run-time warning "All inputs of this cat operator must share the same
quantization parameters" cannot arise; ``cat_nodes`` records it per cat and ``cat_warning`` whether
that warning was seen while the package ran.

Importing torchao's x86 quantizer registers inductor passes process-wide (it sets
``torch._inductor.config.pre_grad_custom_pass`` and freezing patterns); this module imports it
only when a variant is built.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from ...warninglines import caught_warnings
from ..base import MacTally
from ...quantize.settings import check_method
from ..calibration import FLOAT_FRONTEND, batches, select_calibration
from .export import compile_package, export_program, load_pt2, package_op_census, pt2_available

__all__ = ["ARTIFACT_NAME", "CAT_WARNING", "ENGINE", "build_package", "graph_census", "pt2e_available",
           "pt2e_quantizer", "quantize_pt2e", "run_package", "torchao_version"]

ARTIFACT_NAME = "model.int8-static.pt2"
ENGINE = "torchao PT2E X86InductorQuantizer + AOTInductor"
CAT_WARNING = "All inputs of this cat operator must share the same quantization parameters"
_COMPUTE = ("aten.conv2d.", "aten.convolution.", "aten.linear.")
_INT8_COMPILED = ("_qconv", "_qlinear")


def torchao_version() -> str | None:
    try:
        import torchao
    except Exception:  # noqa: BLE001 - any import failure means "not usable"
        return None
    return getattr(torchao, "__version__", "unknown")


def pt2e_available() -> tuple[bool, str]:
    """``(True, detail)`` when torchao's PT2E and a C++ compiler for AOTInductor are both here."""
    ok, why = pt2_available()
    if not ok:
        return False, why
    try:
        from torchao.quantization.pt2e.quantize_pt2e import convert_pt2e, prepare_pt2e  # noqa: F401
        from torchao.quantization.pt2e.quantizer import x86_inductor_quantizer  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return False, (f"torchao PT2E is unavailable ({type(e).__name__}: {str(e)[:160]}); "
                       "pip install -c constraints-cpu.txt torchao")
    return True, f"torchao {torchao_version()}; {why}"


# ---------------------------------------------------------------- quantise
def pt2e_quantizer(*, calibration: str = "minmax", reduce_range: bool = False, exclude_modules=()):
    """``(X86InductorQuantizer, observer name)``: the x86 default config (uint8 per-tensor
    activations, int8 per-channel symmetric weights) with the activation observer chosen as in
    :func:`drift_edge.backends.torchscript.quantize.static_qconfig` (minmax -> MinMaxObserver, percentile/entropy ->
    HistogramObserver); the float front end and ``exclude_modules`` get no config."""
    import torchao.quantization.pt2e.quantizer.x86_inductor_quantizer as xiq
    from torchao.quantization.pt2e import HistogramObserver, MinMaxObserver

    cfg = xiq.get_default_x86_inductor_quantization_config(reduce_range=reduce_range)
    obs = MinMaxObserver if check_method(calibration) == "minmax" else HistogramObserver
    act = dataclasses.replace(cfg.input_activation, observer_or_fake_quant_ctr=obs.with_args(eps=2 ** -12))
    cfg = dataclasses.replace(cfg, input_activation=act, output_activation=act)
    q = xiq.X86InductorQuantizer().set_global(cfg)
    for name in (*FLOAT_FRONTEND, *exclude_modules):
        q.set_module_name_qconfig(name, None)
    return q, obs.__name__


def quantize_pt2e(model, calib_x: np.ndarray, *, calibration: str = "minmax", reduce_range: bool = False,
                  exclude_modules=(), batch_size: int = 16, dynamic_batch: bool = True):
    """export -> prepare_pt2e -> calibrate on ``calib_x`` -> convert_pt2e.
    Returns ``(converted GraphModule, info)``. ``dynamic_batch`` is the calibration graph's (so that
    calibration runs in batches of ``batch_size``), not the package's."""
    from torchao.quantization.pt2e.quantize_pt2e import convert_pt2e, prepare_pt2e

    calib = select_calibration(calib_x)
    t0 = time.perf_counter()
    ep, info = export_program(model, torch.from_numpy(calib[:2].copy()), dynamic_batch=dynamic_batch)
    quantizer, observer = pt2e_quantizer(calibration=calibration, reduce_range=reduce_range,
                                         exclude_modules=exclude_modules)
    prepared = prepare_pt2e(ep.module(), quantizer)
    bs = batch_size if info["dynamic_batch"] else 1
    with torch.no_grad():
        for b in batches(calib, bs):
            prepared(torch.from_numpy(np.ascontiguousarray(b, dtype=np.float32)))
    converted = convert_pt2e(prepared)
    info.update(observer=observer, n_calib=len(calib), quantize_s=round(time.perf_counter() - t0, 3))
    return converted, info


# ---------------------------------------------------------------- census
def _module_name(node) -> str:
    stack = node.meta.get("nn_module_stack") or {}
    if not stack:
        return ""
    path = list(stack.values())[-1][0]
    return path.removeprefix("L['self'].")


def _producer(arg) -> str:
    return str(arg.target) if isinstance(arg, torch.fx.Node) and arg.op == "call_function" else ""


def graph_census(converted, float_macs: dict[str, int]) -> dict:
    """Int8 MAC share, op census, float islands and the cat inputs' quantisation of a converted
    PT2E graph (see the module docstring)."""
    from collections import Counter
    ops: Counter = Counter()
    tally = MacTally()
    int8_modules, cats = [], []
    for node in converted.graph.nodes:
        if node.op != "call_function":
            continue
        target = str(node.target)
        ops[target] += 1
        if target.startswith(_COMPUTE):
            name = _module_name(node)
            is_int = (_producer(node.args[0]).startswith("quantized_decomposed.dequantize_per_tensor")
                      and len(node.args) > 1
                      and _producer(node.args[1]).startswith("quantized_decomposed.dequantize_per_channel"))
            tally.add(node.name, name, float_macs.get(name), is_int)
            if is_int:
                int8_modules.append(name)
        elif target.startswith("aten.cat."):
            qp = []
            for a in node.args[0]:
                if _producer(a).startswith("quantized_decomposed.dequantize_per_tensor"):
                    qp.append(tuple(float(v) if isinstance(v, (int, float)) else str(v) for v in a.args[1:3]))
                else:
                    qp.append(None)
            quantized = [p for p in qp if p is not None]
            cats.append({"node": node.name, "module": _module_name(node), "inputs": len(qp),
                         "inputs_quantized": len(quantized),
                         "shared_qparams": (len(set(quantized)) <= 1) if quantized else None})
    return {"op_census": dict(sorted(ops.items())), **tally.coverage(), "int8_modules": int8_modules,
            "cat_nodes": cats}


def _compiled_summary(calls: dict[str, int]) -> dict:
    q = sum(v for k, v in calls.items() if k.startswith(_INT8_COMPILED))
    f = sum(v for k, v in calls.items() if not k.startswith(_INT8_COMPILED)
            and ("convolution" in k or "linear" in k or k.startswith(("addmm", "mm"))))
    return {"int8_compute_calls": int(q), "float_compute_calls": int(f)}


# ---------------------------------------------------------------- one build
def build_package(model, final: Path, excluded, *, calib: np.ndarray, float_macs: dict, metadata_of,
                  calibration: str, reduce_range: bool, freezing: bool, dynamic_batch: bool,
                  threads: int | None):
    """Quantise ``model`` (``excluded``: modules kept in float), take the graph census, compile the
    package to ``final`` with the metadata ``metadata_of(quantize info)`` (a dict) embedded and
    check that it lowered to oneDNN int8 and reads back. Returns ``(loaded package, info)``;
    ``info`` holds the graph census, the compile record and the compiled-op census (the thread
    count in force is known once the package has run: :func:`run_package`)."""
    # calibration runs in batches of 16 on a dynamic-batch graph; the package gets ``dynamic_batch``
    converted, info = quantize_pt2e(model, calib, calibration=calibration, reduce_range=reduce_range,
                                    exclude_modules=excluded, dynamic_batch=True)
    out: dict = {"excluded": list(excluded), "observer": info["observer"], "activation_dtype": "uint8",
                 "quantize_s": info["quantize_s"]}
    out.update(graph_census(converted, float_macs))
    ep, info2 = export_program(converted, torch.from_numpy(calib[:2].copy()), dynamic_batch=dynamic_batch)
    out.update(dynamic_batch=info2["dynamic_batch"], batch_range=info2["batch_range"])
    if "batch_note" in info2:
        out["batch_note"] = info2["batch_note"]
    embedded = metadata_of(info)
    comp = compile_package(ep, final, json.dumps(embedded, sort_keys=True), freezing=freezing, threads=threads)
    out.update({k: comp[k] for k in ("compiler", "cxx", "cxx_version", "compile_s", "frozen", "dynamic_threads",
                                     "cpu_isa", "compiled_for_threads")})
    out["export_s"] = round(info2["export_s"], 3)
    calls = package_op_census(final)
    out["compiled_ops"] = calls
    out.update(_compiled_summary(calls))
    n_graph_int8 = len(out["int8_modules"])
    if n_graph_int8 and out["int8_compute_calls"] == 0:
        raise RuntimeError(f"{final.name}: none of the {n_graph_int8} int8 conv/linear nodes was lowered to an "
                           "oneDNN int8 op (is freezing on, under no_grad?); the package would run in float")
    if out["int8_compute_calls"] != n_graph_int8:
        out["lowering_note"] = (f"{out['int8_compute_calls']} int8 compute calls in the package for "
                                f"{n_graph_int8} int8 conv/linear nodes in the graph")
    loaded = load_pt2(final)
    if loaded.metadata.get("precision") != "int8-static":
        raise RuntimeError(f"{final.name}: embedded metadata missing after save")
    return loaded, out


def run_package(loaded, x: np.ndarray, batch: int = 16) -> tuple[np.ndarray, dict]:
    """The logits of ``x`` through a loaded package, and what the run showed: ``cat_warning``
    (whether the cat warning was seen) and ``threads_in_force``."""
    with caught_warnings() as caught:
        logits = np.concatenate([loaded(np.ascontiguousarray(b)) for b in batches(x, batch)], 0)
    return logits, {"cat_warning": any(CAT_WARNING in str(w.message) for w in caught),
                    "threads_in_force": loaded.info["threads_in_force"]}
