"""``quantize_variants``: every int8 variant, its coverage and its honest accuracy retention.

Three steps per variant, kept apart: *build* (quantise, save, census, predictions from the saved
file: :func:`build_variant`), *judge* (accuracy drop against the tolerance: :func:`judge`) and
*record* (the manifest record). The settings are one frozen :class:`QuantSettings`.
"""
from __future__ import annotations

import copy
import shutil
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
import torch

from ..errors import BadInput
from ..fileio import sha256_file
from ..hostinfo import has_vnni, isa_record
from ..metrics import retention
from ..warninglines import warning_lines
from . import onnx_int8, torch_int8
from .activation import ACTIVATION_DTYPES, ACTIVATIONS, TimingPlan, check_activation, choose_activation
from .calibration import check_method, labelled_samples, select_calibration
from .census import float_module_macs, nodes_in_scopes, onnx_census, torch_census
from .ort_census import ort_optimized_census

MODES = ("dynamic", "static")
RUNTIMES = ("torchscript", "onnxruntime")
WEIGHTS = ("trained", "random-init")
# Kept in float by the accuracy-aware fallback: the first convolution of the ratio stream, the
# differential branch (|F_X - F_R| and its conv) and the MLP head.
SENSITIVE_SCOPES = ("enc_r.stem.0", "diff", "head")
# Always float in ONNX static (as in torch, see torch_int8.FLOAT_FRONTEND): the ratio and
# normalisation front-end costs no MACs and 8-bit reflectance in front of a division is lossy.
FLOAT_FRONTEND = torch_int8.FLOAT_FRONTEND
#: kept for callers of the old name: explicit activation choice -> QuantType name
ORT_ACTIVATIONS = dict(ACTIVATION_DTYPES)
RANDOM_NOTE = "random weights: retention not meaningful"
_RETENTION = ("accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine")
_CENSUS = ("int8_mac_share", "op_census", "float_islands", "float_island_modules", "macs_total", "macs_int8")


def artifact_name(mode: str, runtime: str) -> str:
    return f"model.int8-{mode}.{'ts' if runtime == 'torchscript' else 'onnx'}"


def tolerance_status(stats: dict, tolerance_pts: float, suffix: str = "") -> tuple[str, str | None]:
    """``(status, failure)`` from a retention verdict (drift_edge.retention): ``ok`` within
    tolerance; ``failed-tolerance`` only when the drop is beyond it *and* significant (its 95 %
    interval excludes the tolerance, exact McNemar p < 0.05); ``inconclusive`` otherwise, with the
    sample count that would decide."""
    v = stats.get("verdict")
    if v == "ok":
        return "ok", None
    lo, hi = stats["drop_ci_pts"]
    what = (f"accuracy drop {stats['drop_pts']:.2f} pts [{lo:.2f}, {hi:.2f}] vs tolerance {tolerance_pts:g} pts "
            f"(n={stats['n']}, b={stats['b']}, c={stats['c']}, McNemar p={stats['mcnemar_p']:.3g}){suffix}")
    if v == "failed-tolerance":
        return "failed-tolerance", what
    more = f"; about {stats['n_to_decide']} samples would decide" if stats.get("n_to_decide") else ""
    return "inconclusive", f"{what}: beyond the tolerance but not significantly{more}"


def shown_stats(stats: dict | None, judged: bool) -> dict | None:
    """The retention statistics a record shows: all of them on trained weights; on random
    weights only what does not need meaningful labels (agreement, KL, cosine)."""
    if stats is None:
        return None
    if judged:
        return stats
    return {k: stats.get(k) for k in ("n", "top1_agreement", "kl_mean", "logit_cosine")}


def passes(accuracy_delta: float, tolerance_pts: float) -> bool:
    return accuracy_delta * 100.0 >= -float(tolerance_pts) - 1e-9


def _parse_modes(modes) -> tuple[str, ...]:
    items = tuple(m.strip() for m in (modes.split(",") if isinstance(modes, str) else modes) if m.strip())
    bad = [m for m in items if m not in MODES]
    if bad:
        raise BadInput(f"unknown quantisation mode {bad[0]!r}; valid: {', '.join(MODES)}")
    return items


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class QuantSettings:
    """What to build and how to judge it. Build with :meth:`create` (validates, raises BadInput).

    ``ort_activation``: ``"auto"`` measures U8S8 against S8S8 on this host (see
    :mod:`.activation`), ``"uint8"``/``"int8"`` force one. ``reduce_range`` (7-bit weights)
    defaults to hosts without VNNI. ``timing`` is how ``auto`` measures."""
    modes: tuple[str, ...] = MODES
    calibration: str = "minmax"
    tolerance_pts: float = 1.0
    weights: str = "trained"
    n_calib: int | None = None
    ort_activation: str = "auto"
    reduce_range: bool = False
    sensitive_scopes: tuple[str, ...] = SENSITIVE_SCOPES
    timing: TimingPlan = field(default_factory=TimingPlan)

    @classmethod
    def create(cls, *, modes=MODES, calibration: str = "minmax", tolerance_pts: float = 1.0,
               weights: str = "trained", n_calib: int | None = None, ort_activation: str = "auto",
               reduce_range: bool | None = None, sensitive_scopes=SENSITIVE_SCOPES,
               timing: TimingPlan | None = None) -> QuantSettings:
        if weights not in WEIGHTS:
            raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
        if n_calib is not None and int(n_calib) < 1:
            raise BadInput(f"n_calib must be >= 1, got {n_calib}")
        return cls(modes=_parse_modes(modes), calibration=check_method(calibration),
                   tolerance_pts=float(tolerance_pts), weights=weights,
                   n_calib=None if n_calib is None else int(n_calib),
                   ort_activation=check_activation(ort_activation),
                   reduce_range=(not has_vnni()) if reduce_range is None else bool(reduce_range),
                   sensitive_scopes=tuple(sensitive_scopes), timing=timing or TimingPlan())

    @property
    def judged(self) -> bool:
        """Only trained weights have an accuracy worth judging (and recording)."""
        return self.weights == "trained"


@dataclass(frozen=True)
class QuantJob:
    """The fp32 model, its reference predictions and the data, shared by every variant."""
    model: torch.nn.Module
    onnx_fp32: Path
    out_dir: Path
    tmp: Path
    calib: np.ndarray
    eval_x: np.ndarray
    eval_y: np.ndarray
    ref: np.ndarray
    num_classes: int
    float_macs: dict
    metadata: dict
    sensitive: tuple[str, ...]
    host_isa: dict


@dataclass
class _OnnxWork:
    """Built once, reused by every ONNX variant and fallback attempt."""
    pre: Path | None = None
    calibration_cache: Path | None = None
    activation: str | None = None             # resolved activation type ("uint8" | "int8")
    activation_choice: dict | None = None


@dataclass
class Built:
    """One build attempt: what was kept in float, what runs in int8, how close it is to fp32."""
    excluded: list[str]
    census: dict
    retention: dict
    extra: dict = field(default_factory=dict)     # recorded as is (observer, activation, ORT census...)


# ----------------------------------------------------------------------------- public entry
def quantize_variants(model, onnx_fp32: Path, out_dir: Path, *, modes=MODES, calib_x: np.ndarray,
                      eval_x: np.ndarray, eval_y: np.ndarray, metadata: dict[str, str],
                      tolerance_pts: float = 1.0, calibration: str = "minmax", weights: str = "trained",
                      n_calib: int | None = None, ort_activation: str = "auto",
                      settings: QuantSettings | None = None, runtimes=RUNTIMES) -> list[dict]:
    """Write ``model.int8-{dynamic,static}.{ts,onnx}`` into ``out_dir``; one record per artifact
    (``runtimes``: a subset of ``RUNTIMES``, the formats the export asked for).

    Each artifact is evaluated from the saved file on ``eval_x``/``eval_y`` against the fp32
    PyTorch ``model`` on the same samples. A static variant that loses more than
    ``tolerance_pts`` accuracy points is retried with ``SENSITIVE_SCOPES`` kept in float; if it
    still fails the record says ``failed-tolerance``. An exception in one variant gives
    ``status: "failed"`` with ``error``; the other variants go on. ``n_calib`` limits the
    calibration samples (default: all of ``calib_x``). ``ort_activation`` ("auto" | "uint8" |
    "int8") picks the ONNX Runtime static activation type. ``settings``, when given, replaces
    every keyword knob (``modes`` .. ``ort_activation``).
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
    ref = torch_int8.run_torch(fp32, eval_x)
    present = {n for n, _ in fp32.named_modules()}
    tmp = Path(tempfile.mkdtemp(prefix=".quantize-", dir=out_dir))
    job = QuantJob(model=fp32, onnx_fp32=onnx_fp32, out_dir=out_dir, tmp=tmp, calib=calib, eval_x=eval_x,
                   eval_y=eval_y, ref=ref,
                   num_classes=int(getattr(getattr(fp32, "config", None), "num_classes", ref.shape[1])),
                   float_macs=float_module_macs(fp32, eval_x[:1]), metadata=dict(metadata),
                   sensitive=tuple(s for s in settings.sensitive_scopes if s in present), host_isa=isa_record())
    work = _OnnxWork()
    try:
        return [_variant(mode, runtime, job, settings, work) for mode in settings.modes
                for runtime in RUNTIMES if runtime in runtimes]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ----------------------------------------------------------------------------- judge
def judge(built: Built, settings: QuantSettings) -> tuple[str, str | None]:
    """``(status, failure)``: random weights are not judged; trained ones against the tolerance."""
    if not settings.judged:
        return "ok", None
    kept = (" after keeping " + ", ".join(built.excluded) + " in float") if built.excluded else ""
    return tolerance_status(built.retention["stats"], settings.tolerance_pts, kept)


def _needs_fallback(mode: str, built: Built, job: QuantJob, settings: QuantSettings) -> bool:
    return (settings.judged and mode == "static" and bool(job.sensitive) and not built.excluded
            and not passes(built.retention["accuracy_delta"], settings.tolerance_pts))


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
            "tolerance": ({"max_accuracy_drop_pts": settings.tolerance_pts} if settings.judged else "not-applied")}


def _shown_retention(r: dict, settings: QuantSettings) -> dict:
    """Random weights carry no accuracy (labels are meaningless); agreement and cosine stay."""
    out = {k: r.get(k) for k in _RETENTION}
    if not settings.judged:
        out.update(accuracy=None, f1=None, accuracy_delta=None)
    out["retention"] = shown_stats(r.get("stats"), settings.judged)
    return out


def _fill(rec: dict, attempts: list[Built], status: str, failure: str | None, settings: QuantSettings) -> None:
    final = attempts[-1]
    rec.update({k: final.census[k] for k in _CENSUS})
    rec.update(_shown_retention(final.retention, settings))
    rec["excluded"] = list(final.excluded)
    rec.update(final.extra)
    if len(attempts) > 1:
        rec["attempts"] = [{"excluded": a.excluded, "int8_mac_share": a.census["int8_mac_share"],
                            **{k: v for k, v in _shown_retention(a.retention, settings).items()
                               if k in ("accuracy", "accuracy_delta", "top1_agreement")}} for a in attempts]
    rec["status"] = status
    if failure:
        rec["failure"] = failure
    if not settings.judged:
        rec["accuracy_note"] = RANDOM_NOTE


def _variant(mode: str, runtime: str, job: QuantJob, settings: QuantSettings, work: _OnnxWork) -> dict:
    rec = _base_record(mode, runtime, job, settings)
    final = job.out_dir / rec["path"]
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            attempts = [build_variant(mode, runtime, final, [], job, settings, work)]
            if _needs_fallback(mode, attempts[0], job, settings):
                attempts.append(build_variant(mode, runtime, final, list(job.sensitive), job, settings, work))
            status, failure = judge(attempts[-1], settings)
            _fill(rec, attempts, status, failure, settings)
            rec["sha256"] = sha256_file(final)
            rec["bytes"] = final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            rec["status"] = "failed"
            rec["error"] = f"{type(exc).__name__}: {exc}"
            rec["traceback"] = traceback.format_exc(limit=6)
            if final.exists():
                rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size
    rec["build_seconds"] = round(time.perf_counter() - t0, 2)   # quantise + census + evaluation, all attempts
    lines = warning_lines(caught)
    if lines:
        rec["warnings"] = lines
    return rec


# ----------------------------------------------------------------------------- build
def _embedded(mode: str, runtime: str, job: QuantJob, settings: QuantSettings, excluded: list[str],
              extra: dict) -> dict:
    q = {"precision": f"int8-{mode}", "runtime": runtime, "host_isa": job.host_isa,
         "reduce_range": settings.reduce_range, "weights": settings.weights, "excluded": excluded,
         "float_frontend": list(FLOAT_FRONTEND) if mode == "static" else [], **extra}
    if mode == "static":
        q.update({"calibration": settings.calibration, "n_calib": len(job.calib)})
    return {**job.metadata, "precision": f"int8-{mode}", "host_isa": job.host_isa, "quantization": q}


def build_variant(mode: str, runtime: str, final: Path, excluded: list[str], job: QuantJob,
                  settings: QuantSettings, work: _OnnxWork | None = None) -> Built:
    """Quantise one variant with ``excluded`` module scopes kept in float, save it to ``final``,
    take its census and its predictions on the eval data from the saved file."""
    if runtime == "torchscript":
        census, extra, logits = _build_torchscript(mode, final, excluded, job, settings)
    else:
        census, extra, logits = _build_onnx(mode, final, excluded, job, settings, work or _OnnxWork())
    return Built(excluded=list(excluded), census=census,
                 retention=retention(job.ref, logits, job.eval_y, job.num_classes,
                                     tolerance_pts=settings.tolerance_pts), extra=extra)


def _build_torchscript(mode, final, excluded, job: QuantJob, settings: QuantSettings):
    if mode == "dynamic":
        qmodel = torch_int8.torch_dynamic(job.model)
        extra = {}
        meta = {"engine": "torch.ao quantize_dynamic (nn.Linear)", "activation_dtype": "dynamic quint8",
                "weight_dtype": "qint8"}
    else:
        qmodel, observer = torch_int8.torch_static(job.model, job.calib, calibration=settings.calibration,
                                                   reduce_range=settings.reduce_range, exclude_modules=excluded)
        extra = {"observer": observer, "activation_dtype": "quint8"}
        meta = {"engine": "torch.ao FX x86", "observer": observer, "activation_dtype": "quint8",
                "weight_dtype": "qint8 per-channel"}
    census = torch_census(job.float_macs, qmodel)
    torch_int8.save_torchscript(qmodel, job.calib, final, _embedded(mode, "torchscript", job, settings, excluded, meta))
    loaded, embedded = torch_int8.load_torchscript(final)
    if embedded.get("precision") != f"int8-{mode}":
        raise RuntimeError(f"{final.name}: embedded metadata missing after save")
    return census, extra, torch_int8.run_torch(loaded, job.eval_x)


def _build_onnx(mode, final, excluded, job: QuantJob, settings: QuantSettings, work: _OnnxWork):
    if work.pre is None:
        work.pre = onnx_int8.preprocess(job.onnx_fp32, job.tmp / "model.pre.onnx")
        work.calibration_cache = job.tmp / "calibration.json"
    tmp_out = job.tmp / f"{final.stem}.{len(excluded)}.onnx"
    extra: dict = {}
    if mode == "dynamic":
        onnx_int8.quantize_onnx_dynamic(work.pre, tmp_out, reduce_range=settings.reduce_range)
        meta = {"engine": "onnxruntime quantize_dynamic", "weight_dtype": "QInt8"}
        expected_nodes, expected_scopes = [], []
    else:
        scopes = (*FLOAT_FRONTEND, *excluded)

        def build(act: str, dst: Path) -> list[str]:
            return onnx_int8.quantize_onnx_static(work.pre, dst, job.calib, calibration=settings.calibration,
                                                  reduce_range=settings.reduce_range, exclude_scopes=scopes,
                                                  activation_type=ACTIVATIONS[act],
                                                  calibration_cache=work.calibration_cache)
        if work.activation is None and settings.ort_activation == "auto":
            work.activation, chosen_path, work.activation_choice = choose_activation(
                build, job.tmp, job.calib, settings.timing)
            shutil.move(str(chosen_path), tmp_out)
        else:
            if work.activation is None:
                work.activation = settings.ort_activation
                work.activation_choice = {"chosen": work.activation, "how": "requested"}
            build(work.activation, tmp_out)
        pre_graph = onnx.load(str(work.pre), load_external_data=False)   # node names only
        nodes = nodes_in_scopes(pre_graph, scopes)
        fallback = set(nodes_in_scopes(pre_graph, excluded)) if excluded else set()
        act = ACTIVATION_DTYPES[work.activation]
        extra = {"excluded_nodes": [n for n in nodes if n in fallback], "activation_dtype": act,
                 "activation_choice": work.activation_choice}
        meta = {"engine": "onnxruntime quantize_static QDQ per-channel", "activation_dtype": act,
                "weight_dtype": "QInt8", "nodes_to_exclude": nodes,
                "activation_choice": {k: work.activation_choice[k] for k in ("chosen", "how", "p50_ms")
                                      if k in work.activation_choice}}
        expected_nodes, expected_scopes = nodes, scopes
    onnx_int8.embed_metadata(tmp_out, final, _embedded(mode, "onnxruntime", job, settings, excluded, meta))
    census = onnx_census(final)
    if mode == "static" and census["op_census"].get("ConvInteger"):
        raise RuntimeError("static QDQ model contains ConvInteger")
    extra["ort_optimized_census"] = optimized = ort_optimized_census(
        final, expected_float_nodes=expected_nodes, expected_float_scopes=expected_scopes)
    if mode == "static" and optimized["float_conv_unexpected"]:
        warnings.warn(f"{optimized['float_conv_unexpected']} convolution(s) still run in float after ONNX Runtime "
                      f"optimisation: {', '.join(optimized['float_conv_unexpected_nodes'][:5])}", RuntimeWarning)
    return census, extra, onnx_int8.run_onnx(final, job.eval_x, threads=torch.get_num_threads())


__all__ = [
    "FLOAT_FRONTEND",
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
    "quantize_variants",
]
