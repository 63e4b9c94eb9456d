"""NNCF post-training int8 of an OpenVINO model: ``quantize_ir`` (plain ``nncf.quantize``) and
``quantize_ir_accuracy_aware`` (``nncf.quantize_with_accuracy_control``, the fallback's first
stage when plain quantisation loses more than the export tolerance on trained weights);
``build_int8_ir``: one of them from explicit settings, saved as an IR.

Calibration uses the same samples as the other runtimes (``calib_x``, float32 ``[N, B, H, W]``),
fed one sample at a time. The ratio and normalisation front end stays float by default
(``float_frontend=True``, see ``drift_edge.backends.calibration.FLOAT_FRONTEND``): a plain ``nncf.quantize`` puts a
FakeQuantize on the raw bands *in front of the division* (8-bit reflectance, then a ratio: dark
pixels and denominators near eps lose most) and on the clamped ratios. Here every op between the
input and the first weighted layer (Convolution/MatMul) is in ``nncf.IgnoredScope``; the first
convolutions still take int8 inputs, quantised after normalisation. Module scopes (the export's
``SENSITIVE_SCOPES``, given as ``excluded_scopes``) are found through the weight names (``enc_r.stem.0.weight``) the ONNX
export gives each convolution / fully connected layer.

Only numpy at import; openvino and nncf are imported by the functions (after the telemetry opt-out).
"""
from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from ...errors import BadInput
from ...telemetry import disable_telemetry
from ..calibration import labelled_samples, select_calibration
from .ir import save_ir

WEIGHTED = ("Convolution", "GroupConvolution", "MatMul", "ConvolutionBackpropData")
PRESETS = ("performance", "mixed")
TARGET_DEVICES = ("ANY", "CPU", "CPU_SPR")
#: what plain ``nncf.quantize(model, dataset, subset_size=N)`` (as in peer_bench.py) does
PLAIN = {"preset": "performance", "target_device": "ANY", "fast_bias_correction": True, "model_type": None,
         "float_frontend": False, "excluded_scopes": [], "overflow_fix": None}


@dataclass
class NNCFSettings:
    """The knobs of one NNCF run (recorded in the manifest as ``nncf``)."""
    preset: str = "performance"           # "performance" (symmetric activations) | "mixed" (asymmetric)
    target_device: str = "CPU"            # NNCF's hardware config: ANY | CPU | CPU_SPR
    subset_size: int | None = None        # calibration samples used; None = all of calib_x
    fast_bias_correction: bool = True
    model_type: str | None = None         # None or "transformer" (a CNN: None)
    float_frontend: bool = True           # ops before the first weighted layer stay float
    excluded_scopes: list[str] = field(default_factory=list)   # module scopes kept float
    overflow_fix: str | None = None       # None (NNCF's default) | "disable" | "first_layer_only" | "enable"

    def check(self) -> NNCFSettings:
        if self.preset not in PRESETS:
            raise BadInput(f"NNCF preset must be one of {', '.join(PRESETS)}, got {self.preset!r}")
        if self.target_device not in TARGET_DEVICES:
            raise BadInput(f"NNCF target_device must be one of {', '.join(TARGET_DEVICES)}, got {self.target_device!r}")
        if self.model_type not in (None, "transformer"):
            raise BadInput(f"NNCF model_type must be None or 'transformer', got {self.model_type!r}")
        if self.overflow_fix not in (None, "disable", "first_layer_only", "enable"):
            raise BadInput(f"overflow_fix must be None, disable, first_layer_only or enable, got {self.overflow_fix!r}")
        if self.subset_size is not None and int(self.subset_size) < 1:
            raise BadInput(f"subset_size must be >= 1, got {self.subset_size}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


def plain_settings(subset_size: int | None = None) -> NNCFSettings:
    """The settings of a plain ``nncf.quantize`` call (the peer_bench.py baseline)."""
    return NNCFSettings(**{**PLAIN, "subset_size": subset_size})


# ---------------------------------------------------------------- graph helpers (openvino.Model)
def op_census(ov_model) -> dict[str, int]:
    """Op type -> count of an ``openvino.Model`` (``FakeQuantize`` counts what NNCF inserted)."""
    return dict(sorted(Counter(op.get_type_name() for op in ov_model.get_ops()).items()))


def _weight_name(op) -> str:
    """Friendly name of the Constant that feeds a weighted op's second input (through Convert/FQ/...)."""
    if op.get_input_size() < 2:
        return ""
    node = op.input(1).get_source_output().get_node()
    for _ in range(4):
        if node.get_type_name() == "Constant":
            return node.get_friendly_name()
        if node.get_input_size() == 0:
            break
        node = node.input(0).get_source_output().get_node()
    return ""


def ops_in_scopes(ov_model, scopes) -> list[str]:
    """Weighted ops whose weights belong to one of the module ``scopes`` (``enc_r.stem.0``)."""
    scopes = [s for s in scopes if s]
    out = []
    for op in ov_model.get_ordered_ops():
        if op.get_type_name() in WEIGHTED:
            w = _weight_name(op)
            if any(w == s or w.startswith(s + ".") for s in scopes):
                out.append(op.get_friendly_name())
    return out


def front_end_ops(ov_model) -> list[str]:
    """Ops between the inputs and the first weighted layers (normalisation, ratios, clamps):
    everything with no Convolution/MatMul upstream, except Parameters, Constants and the weighted ops."""
    upstream_weighted: dict[str, bool] = {}
    names = []
    for op in ov_model.get_ordered_ops():   # topological order
        name, kind = op.get_friendly_name(), op.get_type_name()
        parents = [op.input(i).get_source_output().get_node() for i in range(op.get_input_size())]
        has = any(upstream_weighted.get(p.get_friendly_name(), False) or p.get_type_name() in WEIGHTED
                  for p in parents)
        upstream_weighted[name] = has
        if not has and kind not in ("Parameter", "Constant", *WEIGHTED, "Result"):
            names.append(name)
    return names


def ignored_scope(ov_model, settings: NNCFSettings):
    """``(nncf.IgnoredScope | None, [op names])`` for the front end and the excluded module scopes."""
    import nncf
    names = (front_end_ops(ov_model) if settings.float_frontend else []) + ops_in_scopes(ov_model, settings.excluded_scopes)
    names = list(dict.fromkeys(names))
    if settings.excluded_scopes and not ops_in_scopes(ov_model, settings.excluded_scopes):
        raise BadInput(f"no weighted layer of the model lies in the scopes {settings.excluded_scopes}")
    return (nncf.IgnoredScope(names=names, validate=False) if names else None), names


@contextlib.contextmanager
def quiet(verbose: bool = False):
    """NNCF logs INFO lines and draws progress bars on stdout: send them to stderr, and silence
    the INFO lines unless ``verbose``, so that a command's stdout stays machine-readable."""
    from nncf.common.logging import nncf_logger
    level = nncf_logger.level
    if not verbose:
        nncf_logger.setLevel(logging.WARNING)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        nncf_logger.setLevel(level)


def _dataset(calib_x: np.ndarray):
    import nncf
    x = select_calibration(calib_x)
    return nncf.Dataset([x[i:i + 1] for i in range(len(x))]), len(x)


def _common_kwargs(settings: NNCFSettings, n: int, ov_model):
    import nncf
    from nncf.quantization.advanced_parameters import (
        AdvancedQuantizationParameters,
        OverflowFix,
    )
    settings.check()
    scope, names = ignored_scope(ov_model, settings)
    kw = {"preset": nncf.QuantizationPreset(settings.preset),
          "target_device": nncf.TargetDevice[settings.target_device],
          "subset_size": int(min(settings.subset_size or n, n)),
          "fast_bias_correction": bool(settings.fast_bias_correction),
          "model_type": nncf.ModelType(settings.model_type) if settings.model_type else None,
          "ignored_scope": scope}
    adv = None
    if settings.overflow_fix is not None:
        adv = AdvancedQuantizationParameters(overflow_fix=OverflowFix(settings.overflow_fix))
    return kw, adv, names


def quantize_ir(ov_model, calib_x: np.ndarray, settings: NNCFSettings | None = None, *, verbose: bool = False,
                **overrides):
    """``nncf.quantize`` of ``ov_model`` (an ``openvino.Model``, not modified) on ``calib_x``.

    ``settings`` default to ``NNCFSettings()`` (float front end, CPU target); keyword overrides
    replace single fields. Returns ``(quantized openvino.Model, info)``; ``info`` holds the settings,
    the calibration count, the ignored op names, the FakeQuantize count and the time taken."""
    disable_telemetry()
    import nncf
    settings = NNCFSettings(**{**(settings or NNCFSettings()).to_dict(), **overrides}).check()
    dataset, n = _dataset(calib_x)
    kw, adv, names = _common_kwargs(settings, n, ov_model)
    t0 = time.perf_counter()
    with quiet(verbose):
        q = nncf.quantize(ov_model.clone(), dataset, advanced_parameters=adv, **kw)
    seconds = time.perf_counter() - t0
    return q, _info(q, settings, kw["subset_size"], names, seconds, "nncf.quantize")


def quantize_ir_accuracy_aware(ov_model, calib_x: np.ndarray, val_x: np.ndarray, val_y: np.ndarray, *,
                               max_drop_pts: float = 1.0, settings: NNCFSettings | None = None,
                               max_num_iterations: int | None = None, verbose: bool = False, **overrides):
    """``nncf.quantize_with_accuracy_control``: quantise, then return layers to float (ranked by
    their effect on the labelled held-out ``val_x``/``val_y``) until accuracy is within
    ``max_drop_pts`` accuracy points of the float model's (an absolute drop; 1.0 pt = 0.01).

    NNCF evaluates both models with the CPU plugin at f32 inference precision. Returns
    ``(model, info)`` like ``quantize_ir``, plus ``max_drop_pts`` and ``n_validation``."""
    disable_telemetry()
    import nncf
    from nncf.quantization.advanced_parameters import AdvancedAccuracyRestorerParameters
    settings = NNCFSettings(**{**(settings or NNCFSettings()).to_dict(), **overrides}).check()
    dataset, n = _dataset(calib_x)
    vx, vy = labelled_samples(val_x, val_y, "validation")
    if max_drop_pts < 0:
        raise BadInput(f"max_drop_pts must be >= 0, got {max_drop_pts}")
    val = nncf.Dataset([(vx[i:i + 1], int(vy[i])) for i in range(len(vx))])

    def validation_fn(compiled, items):
        out = compiled.output(0)
        hits = [float(np.argmax(compiled({0: x})[out], axis=1)[0] == y) for x, y in items]
        return float(np.mean(hits)), hits

    kw, adv, names = _common_kwargs(settings, n, ov_model)
    restorer = AdvancedAccuracyRestorerParameters(
        **({"max_num_iterations": int(max_num_iterations)} if max_num_iterations is not None else {}))
    t0 = time.perf_counter()
    with quiet(verbose):
        q = nncf.quantize_with_accuracy_control(ov_model.clone(), dataset, val, validation_fn,
                                                max_drop=float(max_drop_pts) / 100.0,
                                                drop_type=nncf.DropType.ABSOLUTE,
                                                advanced_quantization_parameters=adv,
                                                advanced_accuracy_restorer_parameters=restorer, **kw)
    seconds = time.perf_counter() - t0
    info = _info(q, settings, kw["subset_size"], names, seconds, "nncf.quantize_with_accuracy_control")
    info.update(max_drop_pts=float(max_drop_pts), n_validation=len(vx))
    return q, info


def _info(q, settings: NNCFSettings, n_calib: int, ignored: list[str], seconds: float, engine: str) -> dict:
    import nncf
    census = op_census(q)
    return {"engine": engine, "nncf_version": nncf.__version__, "settings": settings.to_dict(),
            "n_calib": int(n_calib), "ignored_ops": ignored, "fake_quantize": census.get("FakeQuantize", 0),
            "op_census": census, "seconds": round(seconds, 3)}


def fake_quantize_inputs(ov_model) -> dict[str, int]:
    """How many FakeQuantize ops feed each op type (which layers NNCF made int8)."""
    c: Counter = Counter()
    for op in ov_model.get_ops():
        if op.get_type_name() == "FakeQuantize":
            for t in op.output(0).get_target_inputs():
                c[t.get_node().get_type_name()] += 1
    return dict(sorted(c.items()))


def build_int8_ir(fp32_model, calib_x: np.ndarray, settings: NNCFSettings, xml, metadata_of, *,
                  control: tuple[np.ndarray, np.ndarray] | None = None, max_drop_pts: float = 1.0):
    """One int8 IR at ``xml``: plain NNCF with ``settings``, or, with ``control`` (``(x, y)``, a
    labelled validation split), NNCF's accuracy control to ``max_drop_pts``; saved with the
    metadata ``metadata_of(info)``. Returns ``(quantized openvino.Model, info)``."""
    if control is not None:
        qmodel, info = quantize_ir_accuracy_aware(fp32_model, calib_x, *control, max_drop_pts=max_drop_pts,
                                                  settings=settings)
    else:
        qmodel, info = quantize_ir(fp32_model, calib_x, settings)
    save_ir(qmodel, xml, metadata_of(info))
    return qmodel, info
