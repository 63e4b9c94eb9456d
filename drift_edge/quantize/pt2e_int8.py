"""int8-static through PT2E (``torchao.quantization.pt2e``) compiled into an AOTInductor ``.pt2``.

``torch.export`` -> ``prepare_pt2e`` with torchao's ``X86InductorQuantizer`` -> calibration on
real samples -> ``convert_pt2e`` -> ``torch.export`` again -> AOTInductor package with
``freezing`` on (:mod:`drift_edge.backends.pt2.export`; freezing is what lets inductor fuse the
quantize/dequantize patterns into oneDNN ``qconv``/``qlinear``). Activations uint8 per-tensor
affine (``reduce_range`` on hosts without VNNI), weights int8 per-channel symmetric, as the x86
FX path in :mod:`.torch_int8`. The ratio/normalisation front end (``torch_int8.FLOAT_FRONTEND``)
is always float; the accuracy-aware fallback also keeps ``variants.SENSITIVE_SCOPES`` in float
(``set_module_name_qconfig(name, None)``).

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

import copy
import dataclasses
import json
import time
import shutil
import tempfile
import traceback
import warnings
from pathlib import Path

import numpy as np
import torch

from ..errors import BadInput, storage_error
from ..fileio import sha256_file
from ..hostinfo import int8_saturates, isa_record
from ..retention import retention
from ..warninglines import warning_lines
from . import torch_int8
from .calibration import batches, check_method, labelled_samples, select_calibration
from .census import float_module_macs

__all__ = ["ARTIFACT_NAME", "CAT_WARNING", "ENGINE", "graph_census", "pt2e_available", "pt2e_quantizer",
           "pt2e_static_variant", "quantize_pt2e", "torchao_version"]

ARTIFACT_NAME = "model.int8-static.pt2"
ENGINE = "torchao PT2E X86InductorQuantizer + AOTInductor"
CAT_WARNING = "All inputs of this cat operator must share the same quantization parameters"
FLOAT_FRONTEND = torch_int8.FLOAT_FRONTEND
RANDOM_NOTE = "random weights: retention not meaningful"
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
    from ..backends.pt2.export import pt2_available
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
    :func:`torch_int8.static_qconfig` (minmax -> MinMaxObserver, percentile/entropy ->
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

    from ..backends.pt2.export import export_program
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
    total = int8 = 0
    islands, island_modules, int8_modules, unknown, cats = [], [], [], [], []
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
            macs = float_macs.get(name)
            if macs is None:
                unknown.append(node.name)
                macs = 0
            total += macs
            if is_int:
                int8 += macs
                int8_modules.append(name)
            else:
                islands.append(node.name)
                island_modules.append(name)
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
    return {"op_census": dict(sorted(ops.items())), "int8_mac_share": (int8 / total) if total else 0.0,
            "macs_total": int(total), "macs_int8": int(int8), "float_islands": islands,
            "float_island_modules": island_modules, "int8_modules": int8_modules,
            "unknown_mac_nodes": unknown, "cat_nodes": cats}


def _compiled_summary(calls: dict[str, int]) -> dict:
    q = sum(v for k, v in calls.items() if k.startswith(_INT8_COMPILED))
    f = sum(v for k, v in calls.items() if not k.startswith(_INT8_COMPILED)
            and ("convolution" in k or "linear" in k or k.startswith(("addmm", "mm"))))
    return {"int8_compute_calls": int(q), "float_compute_calls": int(f)}


# ---------------------------------------------------------------- one variant
def _base_record(calib, eval_x, calibration, weights, tolerance_pts, reduce_range) -> dict:
    return {"path": ARTIFACT_NAME, "runtime": "pt2", "precision": "int8-static", "sha256": None, "bytes": None,
            "status": None, "int8_mac_share": None, "op_census": None, "float_islands": None, "excluded": [],
            "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None, "logit_cosine": None,
            "n_samples": len(eval_x), "calibration": calibration, "n_calib": len(calib),
            "host_isa": isa_record(), "reduce_range": bool(reduce_range), "weights": weights,
            "tolerance": ({"max_accuracy_drop_pts": float(tolerance_pts)} if weights == "trained" else "not-applied"),
            "engine": ENGINE, "versions": {"torch": torch.__version__, "torchao": torchao_version()}}


def _embedded(metadata: dict, excluded, info: dict, calibration, n_calib, reduce_range, weights) -> dict:
    q = {"precision": "int8-static", "runtime": "pt2", "engine": ENGINE, "host_isa": isa_record(),
         "reduce_range": bool(reduce_range), "weights": weights, "excluded": list(excluded),
         "float_frontend": list(FLOAT_FRONTEND), "calibration": calibration, "n_calib": int(n_calib),
         "observer": info.get("observer"), "activation_dtype": "uint8 per-tensor affine",
         "weight_dtype": "int8 per-channel symmetric", "torchao": torchao_version()}
    return {**metadata, "precision": "int8-static", "host_isa": isa_record(), "quantization": q}


def _run(model, x: np.ndarray, batch: int) -> np.ndarray:
    return np.concatenate([model(np.ascontiguousarray(b)) for b in batches(x, batch)], 0)


def _build_and_eval(model, final: Path, excluded, *, calib, eval_x, eval_y, ref, num_classes, float_macs,
                    metadata, calibration, reduce_range, weights, freezing, dynamic_batch, threads,
                    tolerance_pts: float | None = None) -> dict:
    from ..backends.pt2.export import (
        compile_package,
        export_program,
        load_pt2,
        package_op_census,
    )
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
    embedded = _embedded(metadata, excluded, info, calibration, len(calib), reduce_range, weights)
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
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        logits = _run(loaded, eval_x, 16)
    out["cat_warning"] = any(CAT_WARNING in str(w.message) for w in caught)
    out["threads_in_force"] = loaded.info["threads_in_force"]
    out.update(retention(ref, logits, eval_y, num_classes, tolerance_pts=tolerance_pts))
    return out


@dataclasses.dataclass
class _Built:
    """One PT2E build: its fallback attempt, what it measured and the package it wrote."""
    attempt: object
    result: dict
    path: Path


def _passes(delta: float, tolerance_pts: float) -> bool:
    from .variants import passes
    return passes(delta, tolerance_pts)


def pt2e_static_variant(model, out_dir, *, calib_x: np.ndarray, eval_x: np.ndarray, eval_y: np.ndarray,
                        metadata: dict, tolerance_pts: float = 1.0, calibration: str = "minmax",
                        weights: str = "trained", n_calib: int | None = None, reduce_range: bool | None = None,
                        freezing: bool = True, dynamic_batch: bool = False, threads: int | None = None) -> dict:
    """Write ``out_dir/model.int8-static.pt2``; return its record (shaped like
    ``quantize_variants``'s). Judged on ``eval_x``/``eval_y`` from the saved package against the
    fp32 PyTorch ``model``; with trained weights a drop of more than ``tolerance_pts`` accuracy
    points is retried with ``SENSITIVE_SCOPES`` in float, then ``failed-tolerance``. No compiler
    or no torchao: ``status: "skipped"`` with ``reason``. An exception: ``status: "failed"``.
    ``dynamic_batch``/``threads``: the package's batch range and thread count, as in
    :func:`drift_edge.backends.pt2.export.export_pt2` (default: batch 1, the caller's thread count)."""
    from .variants import SENSITIVE_SCOPES, WEIGHTS
    calibration = check_method(calibration)
    if weights not in WEIGHTS:
        raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    eval_x, eval_y = labelled_samples(eval_x, eval_y)
    calib = select_calibration(calib_x, n_calib)
    reduce_range = int8_saturates() if reduce_range is None else bool(reduce_range)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / ARTIFACT_NAME
    rec = _base_record(calib, eval_x, calibration, weights, tolerance_pts, reduce_range)
    ok, why = pt2e_available()
    if not ok:
        rec.update(status="skipped", reason=why, n_calib=0)
        return rec
    fp32 = copy.deepcopy(model).eval()
    ref = torch_int8.run_torch(fp32, eval_x)
    num_classes = int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1]))
    float_macs = float_module_macs(fp32, eval_x[:1])
    present = {n for n, _ in fp32.named_modules()}
    sensitive = [s for s in SENSITIVE_SCOPES if s in present]
    kw = {"calib": calib, "eval_x": eval_x, "eval_y": eval_y, "ref": ref, "num_classes": num_classes,
          "float_macs": float_macs, "metadata": dict(metadata), "calibration": calibration,
          "reduce_range": reduce_range, "weights": weights, "freezing": freezing, "dynamic_batch": dynamic_batch,
          "threads": threads, "tolerance_pts": tolerance_pts}
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=".pt2e-", dir=out_dir))   # one folder per attempt, the kept one copied
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            from .fallback import Attempt, climb, ladder

            def build(att: Attempt) -> _Built:
                dst = Path(tempfile.mkdtemp(dir=tmp)) / ARTIFACT_NAME
                return _Built(att, _build_and_eval(fp32, dst, list(att.excluded), **kw), dst)

            def drop(b: _Built) -> float:
                return -100.0 * float(b.result["accuracy_delta"])

            first = build(Attempt())
            chosen, builds, why = first, [first], None
            judged = weights == "trained"
            if judged and sensitive and not _passes(first.result["accuracy_delta"], tolerance_pts):
                # the shared ladder (drift_edge.quantize.fallback), the stage this runtime has: the
                # named sensitive scopes kept in float; first within the tolerance, else the smallest drop
                named = ladder("pt2", saturates=reduce_range, ranked=lambda best: [],
                               named_scopes=tuple(sensitive))[-1]
                chosen, builds, why = climb(first, build, lambda b: _passes(b.result["accuracy_delta"], tolerance_pts),
                                            drop, [named])
            shutil.copyfile(chosen.path, final)
            from .variants import shown_stats, tolerance_status
            result = dict(chosen.result)
            result["retention"] = shown_stats(result.pop("stats", None), judged)   # one copy, redacted
            rec.update({k: v for k, v in result.items() if k != "n_samples"})
            if len(builds) > 1:
                rec["attempts"] = [{"label": x.attempt.label, "stage": x.attempt.stage,
                                    **{k: x.result[k] for k in ("excluded", "accuracy", "accuracy_delta",
                                                                "top1_agreement", "int8_mac_share", "compile_s")},
                                    "drop_pts": round(drop(x), 4), "bought_back_pts": round(drop(first) - drop(x), 4)}
                                   for x in builds]
                rec["fallback"] = {"why": why, "chosen": chosen.attempt.label, "n_attempts": len(builds),
                                   "stages": ["named-scopes"],
                                   "selection": "judged on the held-out samples this record reports; the attempts "
                                                "are tried cheapest first and the first within the tolerance is kept"}
            if not judged:   # random weights: no accuracy is meaningful, agreement and cosine stay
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
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
            rec["status"] = "failed"
            rec["error"] = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0][:300] if str(exc).strip() else ''}"
            rec["traceback"] = traceback.format_exc(limit=6)
            if final.exists():
                rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    rec["total_s"] = round(time.perf_counter() - t0, 3)
    lines = warning_lines(caught)
    if any(CAT_WARNING in str(w.message) for w in caught):
        rec["cat_warning"] = True
    if lines:
        rec["warnings"] = lines
    return rec
