"""ONNX Runtime int8: dynamic (ConvInteger / MatMulInteger) and static QDQ, per-channel; one
build from explicit settings (calibration method, percentile, moving average, activation and
weight types, per-channel, ``reduce_range``, module scopes kept in float). Which settings to try,
and whether a build is good enough, is decided above, by the export's fallback ladder.

Static settings, from measurements on this project's DRIFT exports (x86 with AVX-512 VNNI and
AMX, ORT 1.32; docs/export-and-int8.md, "Int8 quantisation"): QDQ, per-channel int8 weights, uint8 activations
where measured faster (``activation.choose_activation``), ORT's default op types (every op it
can quantise: Conv, Gemm, Add, Concat, MaxPool, ...), default ``extra_options``.
``ActivationSymmetric`` was slower (uint8 with zero point 128 keeps every ReLU as a float op),
``DedicatedQDQPair``, ``ForceQuantizeNoInputCheck`` and ``QuantizeBias=False`` changed nothing
in the optimised graph, quantising only Conv/Gemm lost QLinearAdd/QLinearConcat, and
per-tensor weights were not faster. ``reduce_range`` (7-bit) only on hosts without VNNI.
"""
from __future__ import annotations

import contextlib
import inspect
import json
import sys
from pathlib import Path

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from ...fileio import atomic_write_bytes
from ...quantize.settings import check_method
from ..calibration import batches
from ..onnx_graph import nodes_in_scopes
from . import session  # looked up at each call: the one session factory

CALIBRATION_METHODS = {
    "minmax": CalibrationMethod.MinMax,
    "percentile": CalibrationMethod.Percentile,
    "entropy": CalibrationMethod.Entropy,
}
#: ONNX Runtime weight types of a static build (uint8 weights: U8U8, no saturation without VNNI)
WEIGHT_TYPES = {"int8": QuantType.QInt8, "uint8": QuantType.QUInt8}
#: QuantType name as recorded in artifacts (``weight_dtype``)
WEIGHT_DTYPES = {"int8": "QInt8", "uint8": "QUInt8"}

class NumpyCalibrationReader(CalibrationDataReader):
    """Feeds ``x`` in batches under the model's input name; rewindable."""

    def __init__(self, x: np.ndarray, input_name: str = "bands", batch_size: int = 16):
        self.x = np.asarray(x, dtype=np.float32)
        self.input_name = input_name
        self.batch_size = max(1, int(batch_size))
        self.rewind()

    def get_next(self):
        return next(self._it, None)

    def rewind(self):
        self._it = iter([{self.input_name: b} for b in batches(self.x, self.batch_size)])

    def __len__(self):
        return (len(self.x) + self.batch_size - 1) // self.batch_size


#: ``quantize_static(calibration_cache_path=...)`` (ORT >= 1.2x): calibrate once, quantise many times
HAS_CALIBRATION_CACHE = "calibration_cache_path" in inspect.signature(quantize_static).parameters


def preprocess(src: Path, dst: Path, *, optimize: bool | None = None) -> Path:
    """Symbolic + ONNX shape inference before quantising; ORT's basic graph optimisation too
    when ``optimize`` (default: only if the graph still holds a ``BatchNormalization`` to fold).

    On the toolkit's dynamo exports (BN already folded) the optimisation left the graph
    unchanged and cost ~2 s on paper DRIFT, so it is skipped there."""
    if optimize is None:
        graph = onnx.load(str(src), load_external_data=False).graph
        optimize = any(n.op_type == "BatchNormalization" for n in graph.node)
    quant_pre_process(str(src), str(dst), skip_optimization=not optimize)
    return dst


def input_name(path: Path) -> str:
    m = onnx.load(str(path), load_external_data=False)
    inits = {i.name for i in m.graph.initializer}
    return next(i.name for i in m.graph.input if i.name not in inits)


def quantize_onnx_dynamic(pre: Path, dst: Path, *, reduce_range: bool) -> Path:
    quantize_dynamic(str(pre), str(dst), weight_type=QuantType.QInt8, per_channel=False,
                     reduce_range=reduce_range)
    return dst


def quantize_onnx_static(pre: Path, dst: Path, calib_x: np.ndarray, *, calibration: str = "minmax",
                         reduce_range: bool = False, exclude_scopes=(), batch_size: int = 16,
                         activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                         calibration_cache: Path | None = None, per_channel: bool = True,
                         percentile: float | None = None, moving_average: bool = False) -> list[str]:
    """QDQ, per-channel, U8S8 by default. Returns the node names kept in float
    (``nodes_to_exclude``), found from module scopes in the pre-processed graph.
    ``percentile`` (with ``calibration="percentile"``): ORT's ``CalibPercentile`` (default
    99.999); ``moving_average``: ``CalibMovingAverage`` (MinMax averaged over batches).

    With ``calibration_cache`` (a path), the first call calibrates and saves the tensor ranges
    and later calls (another activation type, more scopes kept in float) reuse them: the ranges
    do not depend on either. They do depend on the calibration settings: give one cache path per
    calibration (the ladder's ``Attempt.calibration_key``)."""
    method = CALIBRATION_METHODS[check_method(calibration)]
    model = onnx.load(str(pre))
    exclude = nodes_in_scopes(model, exclude_scopes) if exclude_scopes else []
    reader = NumpyCalibrationReader(calib_x, input_name(pre), batch_size)
    kw = {}
    if calibration_cache is not None and HAS_CALIBRATION_CACHE:
        kw["calibration_cache_path"] = str(calibration_cache)
    extra = {}
    if percentile is not None:
        extra["CalibPercentile"] = float(percentile)
    if moving_average:
        extra["CalibMovingAverage"] = True
    with contextlib.redirect_stdout(sys.stderr):   # the histogram calibrators print progress
        quantize_static(str(pre), str(dst), reader, quant_format=QuantFormat.QDQ, per_channel=per_channel,
                        reduce_range=reduce_range, activation_type=activation_type, weight_type=weight_type,
                        nodes_to_exclude=exclude or None, calibrate_method=method, extra_options=extra, **kw)
    return exclude


def embed_metadata(src: Path, final: Path, metadata: dict) -> Path:
    """Set ``metadata_props['drift_edge'] = json`` and write ``final`` atomically."""
    m = onnx.load(str(src))
    props = {p.key: p.value for p in m.metadata_props}
    props["drift_edge"] = json.dumps(metadata, sort_keys=True)
    onnx.helper.set_model_props(m, props)
    atomic_write_bytes(final, m.SerializeToString())
    return final


def run_onnx(path: Path, x: np.ndarray, *, threads: int = 1, batch_size: int = 64) -> np.ndarray:
    """Logits of ``x`` through a session with the deploy options (:func:`.session.file_session`)."""
    sess = session.file_session(path, max(1, int(threads)))
    name = sess.get_inputs()[0].name
    outs = [sess.run(None, {name: np.ascontiguousarray(b, dtype=np.float32)})[0] for b in batches(x, batch_size)]
    return np.concatenate(outs, 0)


def nodes_in_scopes_path(path: Path, scopes) -> list[str]:
    return nodes_in_scopes(onnx.load(str(path)), scopes) if scopes else []
