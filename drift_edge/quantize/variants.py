"""``quantize_variants``: every int8 variant, its coverage and its honest accuracy retention."""
from __future__ import annotations

import copy
import shutil
import tempfile
import traceback
import warnings
from pathlib import Path

import numpy as np
import torch
from onnxruntime.quantization import QuantType

from ..errors import BadInput
from ..fileio import sha256_file
from ..hostinfo import has_vnni, isa_record
from ..metrics import retention
from . import onnx_int8, torch_int8
from .calibration import check_method, select_calibration
from .census import float_module_macs, onnx_census, torch_census

MODES = ("dynamic", "static")
RUNTIMES = ("torchscript", "onnxruntime")
WEIGHTS = ("trained", "random-init")
# Kept in float by the accuracy-aware fallback: the first convolution of the ratio stream, the
# differential branch (|F_X - F_R| and its conv) and the MLP head.
SENSITIVE_SCOPES = ("enc_r.stem.0", "diff", "head")
# Always float in ONNX static (as in torch, see torch_int8.FLOAT_FRONTEND): the ratio and
# normalisation front-end costs no MACs and 8-bit reflectance in front of a division is lossy.
FLOAT_FRONTEND = torch_int8.FLOAT_FRONTEND
ORT_ACTIVATIONS = {"int8": "QInt8", "uint8": "QUInt8"}
RANDOM_NOTE = "random weights: retention not meaningful"


def artifact_name(mode: str, runtime: str) -> str:
    return f"model.int8-{mode}.{'ts' if runtime == 'torchscript' else 'onnx'}"


def passes(accuracy_delta: float, tolerance_pts: float) -> bool:
    return accuracy_delta * 100.0 >= -float(tolerance_pts) - 1e-9


def _warning_lines(caught) -> list[str]:
    seen: list[str] = []
    for w in caught:
        line = f"{w.category.__name__}: {str(w.message).strip().splitlines()[0][:200]}"
        if line not in seen:
            seen.append(line)
    return seen[:10]


def quantize_variants(model, onnx_fp32: Path, out_dir: Path, *, modes=MODES, calib_x: np.ndarray,
                      eval_x: np.ndarray, eval_y: np.ndarray, metadata: dict[str, str],
                      tolerance_pts: float = 1.0, calibration: str = "minmax", weights: str = "trained",
                      n_calib: int | None = None, ort_activation: str = "int8") -> list[dict]:
    """Write ``model.int8-{dynamic,static}.{ts,onnx}`` into ``out_dir``; one record per artifact.

    Each artifact is evaluated from the saved file on ``eval_x``/``eval_y`` against the fp32
    PyTorch ``model`` on the same samples. A static variant that loses more than
    ``tolerance_pts`` accuracy points is retried with ``SENSITIVE_SCOPES`` kept in float; if it
    still fails the record says ``failed-tolerance``. An exception in one variant gives
    ``status: "failed"`` with ``error``; the other variants go on. ``n_calib`` limits the
    calibration samples (default: all of ``calib_x``).
    """
    modes = tuple(m.strip() for m in ((modes.split(",")) if isinstance(modes, str) else modes) if m.strip())
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise BadInput(f"unknown quantisation mode {bad[0]!r}; valid: {', '.join(MODES)}")
    calibration = check_method(calibration)
    if weights not in WEIGHTS:
        raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    onnx_fp32, out_dir = Path(onnx_fp32), Path(out_dir)
    if not onnx_fp32.is_file():
        raise FileNotFoundError(f"fp32 ONNX model not found: {onnx_fp32}")
    eval_x = np.ascontiguousarray(np.asarray(eval_x, dtype=np.float32))
    eval_y = np.asarray(eval_y, dtype=np.int64)
    if eval_x.ndim != 4 or len(eval_x) == 0 or len(eval_x) != len(eval_y):
        raise BadInput(f"eval data must be non-empty [N, B, H, W] with N labels, got {list(eval_x.shape)} "
                         f"and {len(eval_y)} labels")
    if ort_activation not in ORT_ACTIVATIONS:
        raise BadInput(f"ort_activation must be one of {', '.join(ORT_ACTIVATIONS)}, got {ort_activation!r}")
    calib = select_calibration(calib_x, n_calib)
    out_dir.mkdir(parents=True, exist_ok=True)

    fp32 = copy.deepcopy(model).eval()
    ref = torch_int8.run_torch(fp32, eval_x)
    num_classes = int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1]))
    float_macs = float_module_macs(fp32, eval_x[:1])
    present = {n for n, _ in fp32.named_modules()}
    sensitive = [s for s in SENSITIVE_SCOPES if s in present]
    ctx = dict(model=fp32, ref=ref, num_classes=num_classes, float_macs=float_macs, calib=calib,
               eval_x=eval_x, eval_y=eval_y, metadata=dict(metadata), tolerance_pts=float(tolerance_pts),
               calibration=calibration, weights=weights, reduce_range=not has_vnni(), host_isa=isa_record(),
               sensitive=sensitive, out_dir=out_dir, onnx_fp32=onnx_fp32, pre=None,
               ort_activation=ort_activation)
    records = []
    tmp = Path(tempfile.mkdtemp(prefix=".quantize-", dir=out_dir))
    ctx["tmp"] = tmp
    try:
        for mode in modes:
            for runtime in RUNTIMES:
                records.append(_variant(mode, runtime, ctx))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return records


def _base_record(mode: str, runtime: str, ctx: dict) -> dict:
    static = mode == "static"
    return {"path": artifact_name(mode, runtime), "runtime": runtime, "precision": f"int8-{mode}",
            "sha256": None, "bytes": None, "status": None,
            "int8_mac_share": None, "op_census": None, "float_islands": None, "excluded": [],
            "accuracy": None, "f1": None, "accuracy_delta": None, "top1_agreement": None, "logit_cosine": None,
            "n_samples": int(len(ctx["eval_x"])),
            "calibration": ctx["calibration"] if static else None,
            "n_calib": int(len(ctx["calib"])) if static else 0,
            "host_isa": ctx["host_isa"], "reduce_range": ctx["reduce_range"],
            "weights": ctx["weights"],
            "tolerance": ({"max_accuracy_drop_pts": ctx["tolerance_pts"]} if ctx["weights"] == "trained"
                          else "not-applied")}


def _variant(mode: str, runtime: str, ctx: dict) -> dict:
    rec = _base_record(mode, runtime, ctx)
    final = ctx["out_dir"] / rec["path"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            attempts = []
            result = _build_and_eval(mode, runtime, final, [], ctx, rec)
            attempts.append(result)
            judged = ctx["weights"] == "trained"
            ok = passes(result["accuracy_delta"], ctx["tolerance_pts"])
            if judged and not ok and mode == "static" and ctx["sensitive"]:
                result = _build_and_eval(mode, runtime, final, list(ctx["sensitive"]), ctx, rec)
                attempts.append(result)
                ok = passes(result["accuracy_delta"], ctx["tolerance_pts"])
            rec.update({k: result[k] for k in ("int8_mac_share", "op_census", "float_islands", "accuracy", "f1",
                                               "accuracy_delta", "top1_agreement", "logit_cosine")})
            rec.update({"float_island_modules": result["float_island_modules"], "macs_total": result["macs_total"],
                        "macs_int8": result["macs_int8"], "excluded": result["excluded"]})
            if "excluded_nodes" in result:
                rec["excluded_nodes"] = result["excluded_nodes"]
            for key in ("observer", "activation_dtype"):
                if key in result:
                    rec[key] = result[key]
            if len(attempts) > 1:
                rec["attempts"] = [{k: a[k] for k in ("excluded", "accuracy", "accuracy_delta", "top1_agreement",
                                                      "int8_mac_share")} for a in attempts]
            if not judged:
                rec["status"] = "ok"
                rec["accuracy_note"] = RANDOM_NOTE
            else:
                rec["status"] = "ok" if ok else "failed-tolerance"
                if not ok:
                    rec["failure"] = (f"accuracy drop {-result['accuracy_delta'] * 100:.2f} pts exceeds "
                                      f"tolerance {ctx['tolerance_pts']:g} pts"
                                      + (" after keeping " + ", ".join(result["excluded"]) + " in float"
                                         if result["excluded"] else ""))
            rec["sha256"] = sha256_file(final)
            rec["bytes"] = final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            rec["status"] = "failed"
            rec["error"] = f"{type(exc).__name__}: {exc}"
            rec["traceback"] = traceback.format_exc(limit=6)
            if final.exists():
                rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
    lines = _warning_lines(caught)
    if lines:
        rec["warnings"] = lines
    return rec


def _embedded(mode: str, runtime: str, ctx: dict, excluded: list[str], extra: dict) -> dict:
    q = {"precision": f"int8-{mode}", "runtime": runtime, "host_isa": ctx["host_isa"],
         "reduce_range": ctx["reduce_range"], "weights": ctx["weights"], "excluded": excluded,
         "float_frontend": list(FLOAT_FRONTEND) if mode == "static" else [], **extra}
    if mode == "static":
        q.update({"calibration": ctx["calibration"], "n_calib": int(len(ctx["calib"]))})
    return {**ctx["metadata"], "precision": f"int8-{mode}", "host_isa": ctx["host_isa"], "quantization": q}


def _build_and_eval(mode: str, runtime: str, final: Path, excluded: list[str], ctx: dict, rec: dict) -> dict:
    out: dict = {"excluded": list(excluded)}
    if runtime == "torchscript":
        if mode == "dynamic":
            qmodel = torch_int8.torch_dynamic(ctx["model"])
            extra = {"engine": "torch.ao quantize_dynamic (nn.Linear)", "activation_dtype": "dynamic quint8",
                     "weight_dtype": "qint8"}
        else:
            qmodel, observer = torch_int8.torch_static(ctx["model"], ctx["calib"], calibration=ctx["calibration"],
                                                       reduce_range=ctx["reduce_range"], exclude_modules=excluded)
            out["observer"], out["activation_dtype"] = observer, "quint8"
            extra = {"engine": "torch.ao FX x86", "observer": observer, "activation_dtype": "quint8",
                     "weight_dtype": "qint8 per-channel"}
        out.update(torch_census(ctx["float_macs"], qmodel))
        torch_int8.save_torchscript(qmodel, ctx["calib"], final, _embedded(mode, runtime, ctx, excluded, extra))
        loaded, meta = torch_int8.load_torchscript(final)
        if meta.get("precision") != f"int8-{mode}":
            raise RuntimeError(f"{final.name}: embedded metadata missing after save")
        logits = torch_int8.run_torch(loaded, ctx["eval_x"])
    else:
        if ctx["pre"] is None:
            ctx["pre"] = onnx_int8.preprocess(ctx["onnx_fp32"], ctx["tmp"] / "model.pre.onnx")
        tmp_out = ctx["tmp"] / f"{final.stem}.{len(excluded)}.onnx"
        if mode == "dynamic":
            onnx_int8.quantize_onnx_dynamic(ctx["pre"], tmp_out, reduce_range=ctx["reduce_range"])
            extra = {"engine": "onnxruntime quantize_dynamic", "weight_dtype": "QInt8"}
        else:
            act = ORT_ACTIVATIONS[ctx["ort_activation"]]
            nodes = onnx_int8.quantize_onnx_static(ctx["pre"], tmp_out, ctx["calib"], calibration=ctx["calibration"],
                                                   reduce_range=ctx["reduce_range"],
                                                   exclude_scopes=(*FLOAT_FRONTEND, *excluded),
                                                   activation_type=getattr(QuantType, act))
            fallback_nodes = [n for n in nodes if n in set(onnx_int8.nodes_in_scopes_path(ctx["pre"], excluded))]
            out["excluded_nodes"] = fallback_nodes
            out["activation_dtype"] = act
            extra = {"engine": "onnxruntime quantize_static QDQ per-channel", "activation_dtype": act,
                     "weight_dtype": "QInt8", "nodes_to_exclude": nodes}
        onnx_int8.embed_metadata(tmp_out, final, _embedded(mode, runtime, ctx, excluded, extra))
        out.update(onnx_census(final))
        if mode == "static" and out["op_census"].get("ConvInteger"):
            raise RuntimeError("static QDQ model contains ConvInteger")
        logits = onnx_int8.run_onnx(final, ctx["eval_x"], threads=torch.get_num_threads())
    out.update(retention(ctx["ref"], logits, ctx["eval_y"], ctx["num_classes"]))
    return out
