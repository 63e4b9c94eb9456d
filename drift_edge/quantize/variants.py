"""``quantize_variants``: every int8 variant, its coverage and its honest accuracy retention.

Three steps per variant, kept apart: *build* (quantise, save, census, predictions from the saved
file: :func:`build_variant`), *judge* (accuracy drop against the tolerance: :func:`judge`) and
*record* (the manifest record). The settings are one frozen :class:`QuantSettings`.
"""
from __future__ import annotations

import copy
import json
import shutil
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import onnx
import torch
from onnxruntime.quantization import QuantType

from ..errors import BadInput, storage_error
from ..fileio import sha256_file
from ..hostinfo import int8_saturates, isa_record
from ..records import RANDOM_SAFE
from ..retention import retention, within_tolerance
from ..backends import run_batched
from ..backends.torchscript.session import file_session as torchscript_file_session
from ..warninglines import warning_lines
from . import onnx_int8, torch_int8
from .activation import ACTIVATION_DTYPES, ACTIVATIONS, TimingPlan, check_activation, choose_activation
from .calibration import check_method, labelled_samples, select_calibration
from .census import compute_scopes, float_module_macs, nodes_in_scopes, onnx_census, torch_census
from .fallback import FALLBACK_BUDGET_S, RANK_SAMPLES, STAGES, Attempt, climb, ladder, rank_layers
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
#: ONNX Runtime weight types of an attempt (uint8 weights: U8U8, no saturation without VNNI)
WEIGHT_TYPES = {"int8": QuantType.QInt8, "uint8": QuantType.QUInt8}
WEIGHT_DTYPES = {"int8": "QInt8", "uint8": "QUInt8"}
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
    return {k: stats.get(k) for k in RANDOM_SAFE}


def passes(accuracy_delta: float, tolerance_pts: float) -> bool:
    """Whether an accuracy change (a fraction, negative = a drop) is within ``tolerance_pts``: the
    rule of the verdict (:func:`drift_edge.retention.within_tolerance`), which decides every
    runtime's fallback (ONNX Runtime and TorchScript here, PT2E, OpenVINO through its verdict)."""
    return within_tolerance(-float(accuracy_delta), float(tolerance_pts) / 100.0)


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
    #: the fallback stages to try after a first build beyond the tolerance (drift_edge.quantize.fallback)
    fallback: tuple[str, ...] = STAGES[1:]
    fallback_budget_s: float = FALLBACK_BUDGET_S
    #: module scopes kept in float from the first build on (as NNCF's ``ignored_scope``)
    float_scopes: tuple[str, ...] = ()

    @classmethod
    def create(cls, *, modes=MODES, calibration: str = "minmax", tolerance_pts: float = 1.0,
               weights: str = "trained", n_calib: int | None = None, ort_activation: str = "auto",
               reduce_range: bool | None = None, sensitive_scopes=SENSITIVE_SCOPES,
               timing: TimingPlan | None = None, fallback=STAGES[1:],
               fallback_budget_s: float = FALLBACK_BUDGET_S, float_scopes=()) -> QuantSettings:
        if weights not in WEIGHTS:
            raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
        if n_calib is not None and int(n_calib) < 1:
            raise BadInput(f"n_calib must be >= 1, got {n_calib}")
        return cls(modes=_parse_modes(modes), calibration=check_method(calibration),
                   tolerance_pts=float(tolerance_pts), weights=weights,
                   n_calib=None if n_calib is None else int(n_calib),
                   ort_activation=check_activation(ort_activation),
                   reduce_range=int8_saturates() if reduce_range is None else bool(reduce_range),
                   sensitive_scopes=tuple(sensitive_scopes), timing=timing or TimingPlan(),
                   fallback=_parse_stages(fallback), fallback_budget_s=float(fallback_budget_s),
                   float_scopes=tuple(float_scopes))

    @property
    def judged(self) -> bool:
        """Only trained weights have an accuracy worth judging (and recording)."""
        return self.weights == "trained"

    @property
    def first_attempt(self) -> Attempt:
        return Attempt(calibration=self.calibration, reduce_range=self.reduce_range,
                       excluded=tuple(self.float_scopes))


def _parse_stages(stages) -> tuple[str, ...]:
    items = tuple(stages)
    bad = [x for x in items if x not in STAGES[1:]]
    if bad:
        raise BadInput(f"unknown fallback stage {bad[0]!r}; valid: {', '.join(STAGES[1:])}")
    return items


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
    activation: str | None = None             # resolved activation type ("uint8" | "int8")
    activation_choice: dict | None = None
    sensitivity: dict | None = None           # the measured per-layer ranking, shared by both runtimes
    n_built: int = 0

    def calibration_cache(self, tmp: Path, attempt: Attempt) -> Path:
        return tmp / f"calibration.{attempt.calibration_key}.json"


@dataclass
class Built:
    """One build attempt: what was kept in float, what runs in int8, how close it is to fp32."""
    excluded: list[str]
    census: dict
    retention: dict
    extra: dict = field(default_factory=dict)     # recorded as is (observer, activation, ORT census...)
    attempt: Attempt = field(default_factory=Attempt)
    path: Path | None = None                      # the saved file (a staging copy until chosen)
    seconds: float = 0.0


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


def _needs_fallback(mode: str, built: Built, settings: QuantSettings) -> bool:
    return (settings.judged and mode == "static" and bool(settings.fallback)
            and not passes(built.retention["accuracy_delta"], settings.tolerance_pts))


def _drop_pts(b: Built) -> float:
    return -100.0 * b.retention["accuracy_delta"]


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


def _attempt_row(a: Built, first: Built, settings: QuantSettings) -> dict:
    """One fallback attempt as recorded: its settings, what it cost in int8 MAC share and what it
    bought back in accuracy against the first build."""
    row = {"label": a.attempt.label, "stage": a.attempt.stage, "settings": a.attempt.to_dict(),
           "excluded": list(a.excluded), "int8_mac_share": a.census["int8_mac_share"],
           "int8_mac_share_cost": round(first.census["int8_mac_share"] - a.census["int8_mac_share"], 6),
           "seconds": round(a.seconds, 2),
           **{k: v for k, v in _shown_retention(a.retention, settings).items()
              if k in ("accuracy", "accuracy_delta", "top1_agreement")}}
    if settings.judged:
        row["drop_pts"] = round(_drop_pts(a), 4)
        row["bought_back_pts"] = round(_drop_pts(first) - _drop_pts(a), 4)
        row["verdict"] = (a.retention.get("stats") or {}).get("verdict")
    return row


def _fill(rec: dict, attempts: list[Built], final: Built, status: str, failure: str | None,
          settings: QuantSettings, fallback: dict | None = None) -> None:
    rec.update({k: final.census[k] for k in _CENSUS})
    rec.update(_shown_retention(final.retention, settings))
    rec["excluded"] = list(final.excluded)
    rec.update(final.extra)
    rec["reduce_range"] = final.attempt.reduce_range
    if rec["precision"] == "int8-static":
        rec["settings"] = final.attempt.to_dict()
        rec["calibration"] = final.attempt.calibration
    if len(attempts) > 1:
        rec["attempts"] = [_attempt_row(a, attempts[0], settings) for a in attempts]
        rec["fallback"] = {**(fallback or {}), "chosen": final.attempt.label, "n_attempts": len(attempts),
                           "selection": "judged on the held-out samples this record reports; the attempts are "
                                        "tried cheapest first and the first within the tolerance is kept"}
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
            def build(att: Attempt) -> Built:
                dst = job.tmp / f"attempt-{_next(work)}" / final.name    # the artifact's own name
                dst.parent.mkdir()
                return build_variant(mode, runtime, dst, att, job, settings, work)
            first = build(settings.first_attempt)
            chosen, attempts, fallback = first, [first], None
            if _needs_fallback(mode, first, settings):
                chosen, attempts, why = climb(
                    first, build, lambda b: passes(b.retention["accuracy_delta"], settings.tolerance_pts), _drop_pts,
                    _stages(runtime, job, settings, work), budget_s=settings.fallback_budget_s)
                fallback = {"why": why, "stages": list(settings.fallback)}
                if work.sensitivity is not None:
                    fallback["sensitivity"] = _shown_ranking(work.sensitivity)
            _publish(chosen.path, final)
            status, failure = judge(chosen, settings)
            _fill(rec, attempts, chosen, status, failure, settings, fallback)
            rec["sha256"] = sha256_file(final)
            rec["bytes"] = final.stat().st_size
        except Exception as exc:  # noqa: BLE001 - one variant failing must not stop the others
            if storage_error(exc) is not None:   # a full or failing disk stops the export
                raise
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


def _next(work: _OnnxWork) -> int:
    work.n_built += 1
    return work.n_built


def _publish(src: Path, final: Path) -> None:
    """The chosen attempt's file becomes the artifact (the staging folder is swapped in whole by
    the export, so a plain move suffices)."""
    shutil.copyfile(src, final)


def _shown_ranking(ranking: dict, top: int = 8) -> dict:
    return {**{k: ranking[k] for k in ("base_kl", "measured", "of", "seconds", "samples")},
            "layers": [{"scope": r["scope"], "kl": round(r["kl"], 6), "gain": round(r["gain"], 6)}
                       for r in ranking["layers"][:top]]}


def _stages(runtime: str, job: QuantJob, settings: QuantSettings, work: _OnnxWork):
    """The fallback stages the settings ask for, in ladder order."""
    from ..hostinfo import int8_saturates

    def ranked(best: Attempt) -> list[str]:
        if work.sensitivity is None:
            work.sensitivity = _rank(best, job, settings, work)
        return [r["scope"] for r in work.sensitivity["layers"]]

    all_stages = ladder(runtime, saturates=int8_saturates(), ranked=ranked, named_scopes=job.sensitive)
    return [st for name, st in zip(STAGES[1:], all_stages) if name in settings.fallback]


def _rank(best: Attempt, job: QuantJob, settings: QuantSettings, work: _OnnxWork) -> dict:
    """Measured per-layer sensitivity on ONNX Runtime (fast to re-quantise), on at most
    ``RANK_SAMPLES`` held-out samples; the scopes are module names, so TorchScript uses it too."""
    _prepare_onnx(job, work)
    pre_graph = onnx.load(str(work.pre), load_external_data=False)
    candidates = compute_scopes(pre_graph, FLOAT_FRONTEND)
    pick = np.unique(np.linspace(0, len(job.eval_x) - 1, min(RANK_SAMPLES, len(job.eval_x))).round().astype(int))
    x, ref = job.eval_x[pick], job.ref[pick]
    base = best if best.activation is not None else replace(best, activation=work.activation or "uint8")

    def logits_of(att: Attempt) -> np.ndarray:
        dst = job.tmp / f"rank.{_next(work)}.onnx"
        try:
            _quantize_onnx_file(dst, att, job, work)
            return onnx_int8.run_onnx(dst, x, threads=torch.get_num_threads())
        finally:
            dst.unlink(missing_ok=True)

    out = rank_layers(candidates, logits_of, base, ref)
    out["samples"] = int(len(x))
    return out


# ----------------------------------------------------------------------------- build
def _embedded(mode: str, runtime: str, job: QuantJob, settings: QuantSettings, attempt: Attempt,
              extra: dict) -> dict:
    excluded = list(attempt.excluded)
    q = {"precision": f"int8-{mode}", "runtime": runtime, "host_isa": job.host_isa,
         "reduce_range": attempt.reduce_range, "weights": settings.weights, "excluded": excluded,
         "float_frontend": list(FLOAT_FRONTEND) if mode == "static" else [], **extra}
    if mode == "static":
        q.update({"calibration": attempt.calibration, "n_calib": len(job.calib), "settings": attempt.to_dict()})
    return {**job.metadata, "precision": f"int8-{mode}", "host_isa": job.host_isa, "quantization": q}


def build_variant(mode: str, runtime: str, dst: Path, attempt: Attempt, job: QuantJob,
                  settings: QuantSettings, work: _OnnxWork | None = None) -> Built:
    """Quantise one variant with ``attempt``'s settings (``attempt.excluded``: module scopes kept
    in float), save it to ``dst``, take its census and its predictions on the eval data from the
    saved file."""
    t0 = time.perf_counter()
    if runtime == "torchscript":
        census, extra, logits = _build_torchscript(mode, dst, attempt, job, settings)
    else:
        census, extra, logits = _build_onnx(mode, dst, attempt, job, settings, work or _OnnxWork())
    return Built(excluded=list(attempt.excluded), census=census,
                 retention=retention(job.ref, logits, job.eval_y, job.num_classes,
                                     tolerance_pts=settings.tolerance_pts), extra=extra, attempt=attempt,
                 path=dst, seconds=time.perf_counter() - t0)


def _build_torchscript(mode, dst, attempt: Attempt, job: QuantJob, settings: QuantSettings):
    if mode == "dynamic":
        qmodel = torch_int8.torch_dynamic(job.model)
        extra = {}
        meta = {"engine": "torch.ao quantize_dynamic (nn.Linear)", "activation_dtype": "dynamic quint8",
                "weight_dtype": "qint8"}
    else:
        qmodel, observer = torch_int8.torch_static(job.model, job.calib, calibration=attempt.calibration,
                                                   reduce_range=attempt.reduce_range,
                                                   exclude_modules=attempt.excluded,
                                                   moving_average=attempt.moving_average)
        extra = {"observer": observer, "activation_dtype": "quint8"}
        meta = {"engine": "torch.ao FX x86", "observer": observer, "activation_dtype": "quint8",
                "weight_dtype": "qint8 per-channel"}
    census = torch_census(job.float_macs, qmodel)
    torch_int8.save_torchscript(qmodel, job.calib, dst, _embedded(mode, "torchscript", job, settings, attempt, meta))
    ts = torchscript_file_session(dst)          # evaluated through the session that deploys
    embedded = json.loads(ts.info["embedded_metadata"] or "{}")
    if embedded.get("precision") != f"int8-{mode}":
        raise RuntimeError(f"{dst.name}: embedded metadata missing after save")
    return census, extra, run_batched(ts.run, job.eval_x)


def _prepare_onnx(job: QuantJob, work: _OnnxWork) -> None:
    if work.pre is None:
        work.pre = onnx_int8.preprocess(job.onnx_fp32, job.tmp / "model.pre.onnx")


def _quantize_onnx_file(dst: Path, attempt: Attempt, job: QuantJob, work: _OnnxWork) -> list[str]:
    """Static QDQ of the pre-processed graph with ``attempt``'s settings (its activation type
    resolved) into ``dst``; returns the node names kept in float."""
    return onnx_int8.quantize_onnx_static(
        work.pre, dst, job.calib, calibration=attempt.calibration, reduce_range=attempt.reduce_range,
        exclude_scopes=(*FLOAT_FRONTEND, *attempt.excluded), activation_type=ACTIVATIONS[attempt.activation],
        weight_type=WEIGHT_TYPES[attempt.weight], per_channel=attempt.per_channel, percentile=attempt.percentile,
        moving_average=attempt.moving_average, calibration_cache=work.calibration_cache(job.tmp, attempt))


def _resolve_activation(attempt: Attempt, job: QuantJob, settings: QuantSettings, work: _OnnxWork,
                        tmp_out: Path) -> Attempt:
    """The first static build fixes the activation type: requested, or ``auto`` (timed, and
    judged on accuracy for trained weights; see .activation). Writes ``tmp_out`` when it built it."""
    if attempt.activation is not None:
        return attempt
    if work.activation is None and settings.ort_activation == "auto":
        def build(act: str, dst: Path) -> list[str]:
            return _quantize_onnx_file(dst, replace(attempt, activation=act), job, work)

        def drop_of(path: Path) -> float:
            logits = onnx_int8.run_onnx(path, job.eval_x, threads=torch.get_num_threads())
            return -100.0 * retention(job.ref, logits, job.eval_y, job.num_classes)["accuracy_delta"]

        work.activation, chosen_path, work.activation_choice = choose_activation(
            build, job.tmp, job.calib, settings.timing, drop_of=drop_of if settings.judged else None,
            tolerance_pts=settings.tolerance_pts)
        shutil.move(str(chosen_path), tmp_out)
        return replace(attempt, activation=work.activation)
    if work.activation is None:
        work.activation = settings.ort_activation
        work.activation_choice = {"chosen": work.activation, "how": "requested"}
    return replace(attempt, activation=work.activation)


def _build_onnx(mode, dst, attempt: Attempt, job: QuantJob, settings: QuantSettings, work: _OnnxWork):
    _prepare_onnx(job, work)
    tmp_out = dst.parent / f"{dst.stem}.unlabelled.onnx"
    extra: dict = {}
    if mode == "dynamic":
        onnx_int8.quantize_onnx_dynamic(work.pre, tmp_out, reduce_range=attempt.reduce_range)
        meta = {"engine": "onnxruntime quantize_dynamic", "weight_dtype": "QInt8"}
        expected_nodes, expected_scopes = [], []
    else:
        scopes = (*FLOAT_FRONTEND, *attempt.excluded)
        resolved = _resolve_activation(attempt, job, settings, work, tmp_out)
        if not tmp_out.exists():
            _quantize_onnx_file(tmp_out, resolved, job, work)
        attempt = resolved
        pre_graph = onnx.load(str(work.pre), load_external_data=False)   # node names only
        nodes = nodes_in_scopes(pre_graph, scopes)
        fallback = set(nodes_in_scopes(pre_graph, attempt.excluded)) if attempt.excluded else set()
        act = ACTIVATION_DTYPES[attempt.activation]
        extra = {"excluded_nodes": [n for n in nodes if n in fallback], "activation_dtype": act,
                 "weight_dtype": WEIGHT_DTYPES[attempt.weight], "activation_choice": work.activation_choice}
        meta = {"engine": f"onnxruntime quantize_static QDQ {'per-channel' if attempt.per_channel else 'per-tensor'}",
                "activation_dtype": act, "weight_dtype": WEIGHT_DTYPES[attempt.weight], "nodes_to_exclude": nodes,
                "activation_choice": {k: work.activation_choice[k] for k in ("chosen", "how", "p50_ms")
                                      if k in work.activation_choice}}
        expected_nodes, expected_scopes = nodes, scopes
    onnx_int8.embed_metadata(tmp_out, dst, _embedded(mode, "onnxruntime", job, settings, attempt, meta))
    tmp_out.unlink(missing_ok=True)
    census = onnx_census(dst)
    if mode == "static" and census["op_census"].get("ConvInteger"):
        raise RuntimeError("static QDQ model contains ConvInteger")
    extra["ort_optimized_census"] = optimized = ort_optimized_census(
        dst, expected_float_nodes=expected_nodes, expected_float_scopes=expected_scopes)
    if mode == "static" and optimized["float_conv_unexpected"]:
        warnings.warn(f"{optimized['float_conv_unexpected']} convolution(s) still run in float after ONNX Runtime "
                      f"optimisation: {', '.join(optimized['float_conv_unexpected_nodes'][:5])}", RuntimeWarning)
    return census, extra, onnx_int8.run_onnx(dst, job.eval_x, threads=torch.get_num_threads())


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
