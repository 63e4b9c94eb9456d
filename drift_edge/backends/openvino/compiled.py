"""Compile an IR for the CPU with honest batch-1 latency settings, and read back what is in force.

Precisions (drift-edge labels, never OpenVINO's defaults):

- ``fp32``: ``INFERENCE_PRECISION_HINT=f32``. Without a hint, OpenVINO's CPU plugin runs bf16 on
  AVX512-BF16/AMX hosts (f16 on some ARM hosts), so "default" is never called fp32.
- ``bf16``: the hint ``bf16``, where the host's plugin offers it (its ``OPTIMIZATION_CAPABILITIES``
  list ``BF16``); elsewhere ``Unsupported`` with the reason.
- ``int8-static``: an NNCF-quantised IR (FakeQuantize ops); the layers that stay float run at the
  precision recorded in the IR's metadata (``openvino.inference_precision``, ``f32`` or ``bf16``;
  ``f32`` where the host has no bf16).

Threads go through the plugin (``INFERENCE_NUM_THREADS``) with ``PERFORMANCE_HINT=LATENCY``,
``NUM_STREAMS=1``, CPU pinning on, hyper-threading off and any core type; all are read back from
the compiled model (``properties``) with the per-layer runtime precisions of the compiled graph
(``runtime_precisions``).
"""
from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import BadInput
from .availability import DEVICE, openvino_available, reason_of

PRECISIONS = ("fp32", "bf16", "int8-static")
HINTS = {"fp32": "f32", "bf16": "bf16"}
#: OpenVINO element type names -> the hint strings the plugin accepts
_TYPE_TO_HINT = {"float32": "f32", "f32": "f32", "bfloat16": "bf16", "bf16": "bf16", "float16": "f16", "f16": "f16"}
READ_BACK = ("INFERENCE_NUM_THREADS", "NUM_STREAMS", "PERFORMANCE_HINT", "INFERENCE_PRECISION_HINT",
             "EXECUTION_MODE_HINT", "ENABLE_CPU_PINNING", "ENABLE_HYPER_THREADING", "SCHEDULING_CORE_TYPE",
             "EXECUTION_DEVICES", "OPTIMAL_NUMBER_OF_INFER_REQUESTS")
#: compute layers whose runtime precision says what really ran in int8 / bf16 / f32
COMPUTE_LAYERS = ("Convolution", "FullyConnected", "MatMul", "Deconvolution", "GroupConvolution")


class Unsupported(BadInput):
    """OpenVINO cannot run this precision (or at all) on this host; ``reason`` says why.
    A ``BadInput`` (exit code 2): asking for it here is a usage problem, not a bug."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def core():
    """A shared ``openvino.Core`` (after the telemetry opt-out); ``Unsupported`` where OpenVINO cannot run."""
    ok, reason = openvino_available()
    if not ok:
        raise Unsupported(reason)
    global _CORE
    if _CORE is None:
        import openvino as ov
        _CORE = ov.Core()
    return _CORE


_CORE = None


def hint_name(value) -> str:
    """``<Type: 'bfloat16'>`` / ``"bf16"`` -> ``"bf16"``."""
    s = getattr(value, "get_type_name", lambda: str(value))()
    s = str(s).strip().strip("<>").replace("Type: ", "").strip("'\"")
    return _TYPE_TO_HINT.get(s, s)


def host_precisions() -> dict:
    """The CPU plugin's view of this host: default inference precision, capabilities, and the
    reduced float precision it offers (``bf16``, ``f16`` or None)."""
    c = core()
    caps = [str(v) for v in c.get_property(DEVICE, "OPTIMIZATION_CAPABILITIES")]
    default = hint_name(c.get_property(DEVICE, "INFERENCE_PRECISION_HINT"))
    reduced = "bf16" if "BF16" in caps else ("f16" if "FP16" in caps and default == "f16" else None)
    return {"default_inference_precision": default, "optimization_capabilities": caps, "reduced": reduced,
            "device": str(c.get_property(DEVICE, "FULL_DEVICE_NAME"))}


def bf16_supported() -> tuple[bool, str]:
    """``(True, "")`` where the CPU plugin runs bf16 here, else ``(False, reason)``; never raises."""
    try:
        hp = host_precisions()
    except Unsupported as e:
        return False, e.reason
    if hp["reduced"] == "bf16":
        return True, ""
    return False, (f"the CPU plugin offers no bf16 on this host ({hp['device']}; capabilities "
                   f"{', '.join(hp['optimization_capabilities'])}); bf16 needs AVX512-BF16 or AMX")


def latency_config(threads: int | None, *, pin: bool = True) -> dict:
    """Plugin properties for honest, fast batch-1 latency at ``threads`` threads (None: the plugin's choice)."""
    cfg = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1, "ENABLE_CPU_PINNING": bool(pin),
           "ENABLE_HYPER_THREADING": False, "SCHEDULING_CORE_TYPE": "ANY_CORE"}
    if threads is not None:
        t = int(threads)
        if t < 1:
            raise BadInput(f"threads must be >= 1, got {threads}")
        cfg["INFERENCE_NUM_THREADS"] = t
    return cfg


def _readable(value) -> Any:
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, (list, tuple, set)):
        return [_readable(v) for v in value]
    name = getattr(value, "name", None)
    if isinstance(name, str) and not hasattr(value, "get_type_name"):
        return name                      # enums: ExecutionMode.PERFORMANCE -> "PERFORMANCE"
    return hint_name(value)


def read_back(compiled) -> dict:
    """The properties in force on a compiled model (JSON-friendly)."""
    out = {}
    for key in READ_BACK:
        try:
            out[key] = _readable(compiled.get_property(key))
        except Exception:  # noqa: BLE001 - a property this plugin version lacks
            out[key] = None
    return out


def runtime_precisions(compiled) -> dict:
    """Per-layer precisions of the executed graph: ``{"Convolution": {"u8": 25}, ...}`` for the
    compute layers, plus ``fake_quantize`` (FakeQuantize layers left in the executed graph)."""
    counts: dict[str, Counter] = {}
    fq = 0
    for op in compiled.get_runtime_model().get_ops():
        info = op.get_rt_info()
        try:
            layer = info["layerType"].astype(str)
            prec = info["runtimePrecision"].astype(str)
        except Exception:  # noqa: BLE001
            continue
        if layer == "FakeQuantize":
            fq += 1
        if layer in COMPUTE_LAYERS:
            counts.setdefault(layer, Counter())[prec] += 1
    return {**{k: dict(v) for k, v in sorted(counts.items())}, "fake_quantize": fq}


def execution_precision(rt: dict) -> str:
    """One word for what the compute layers ran in: ``int8``, ``bf16``, ``f32`` or ``mixed (...)``."""
    total: Counter = Counter()
    for layer, c in rt.items():
        if layer in COMPUTE_LAYERS:
            for p, n in c.items():
                total["int8" if p in ("u8", "i8") else p] += n
    if not total:
        return "unknown"
    if len(total) == 1:
        return next(iter(total))
    return "mixed (" + ", ".join(f"{p} {n}" for p, n in total.most_common()) + ")"


def _ir_precision(xml_path: Path) -> tuple[str, str | None]:
    from .ir import read_ir_metadata
    meta = read_ir_metadata(xml_path)
    ov_meta = meta.get("openvino") or {}
    return meta.get("precision", "fp32"), ov_meta.get("inference_precision")


def resolve_hint(precision: str, ir_precision: str, ir_inference: str | None) -> tuple[str, str | None]:
    """``(hint to compile with, note)`` for a requested drift-edge precision on this IR; raises
    ``Unsupported``/``BadInput`` for impossible requests."""
    if precision not in PRECISIONS:
        raise BadInput(f"unknown OpenVINO precision {precision!r}; valid: {', '.join(PRECISIONS)}")
    if (precision == "int8-static") != (ir_precision == "int8-static"):
        raise BadInput(f"precision {precision} needs {'an NNCF int8' if precision == 'int8-static' else 'a float'} "
                       f"IR; this one is {ir_precision}")
    if precision == "bf16":
        ok, reason = bf16_supported()
        if not ok:
            raise Unsupported(reason)
        return "bf16", None
    if precision == "int8-static":
        want = ir_inference or "f32"
        if want == "bf16" and not bf16_supported()[0]:
            return "f32", "the IR asks bf16 for its float layers; this host has none, f32 used"
        return want, None
    return HINTS[precision], None


@dataclass
class CompiledIR:
    """A compiled IR and how it was compiled; ``compiled(x)`` returns logits ``[N, C]`` float32.

    With ``batch`` set the model was compiled for that static batch size (a little faster than a
    dynamic batch); another batch size compiles a dynamic-batch model on first use."""
    path: Path
    precision: str
    hint: str
    config: dict
    properties: dict
    runtime_precisions: dict
    execution_precision: str
    threads_requested: int | None
    batch: int | None
    compile_ms: float
    note: str | None = None
    _compiled: Any = field(default=None, repr=False)
    _request: Any = field(default=None, repr=False)
    _model: Any = field(default=None, repr=False)
    _cfg: dict = field(default_factory=dict, repr=False)
    _dynamic: Any = field(default=None, repr=False)

    @property
    def compiled_model(self):
        """The ``openvino.CompiledModel`` (static batch where ``batch`` was given)."""
        return self._compiled

    @property
    def threads_in_force(self) -> int | None:
        return self.properties.get("INFERENCE_NUM_THREADS")

    def _dynamic_request(self):
        if self._dynamic is None:  # the IR as read, with its dynamic batch dimension
            self._dynamic = core().compile_model(self._model, DEVICE, self._cfg).create_infer_request()
        return self._dynamic

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float32)
        req = self._request if self.batch is None or x.shape[0] == self.batch else self._dynamic_request()
        req.infer({0: x})
        return np.array(req.get_output_tensor(0).data, dtype=np.float32, copy=True)

    def input_shape(self) -> list:
        """The IR's own input shape (a dynamic dimension as its text, e.g. ``"?"``)."""
        dims = list(self._model.input(0).get_partial_shape()) if self._model is not None else []
        return [d.get_length() if d.is_static else str(d) for d in dims]

    def record(self) -> dict:
        """What the manifest/bench records about this compilation."""
        return {"inference_precision_hint": self.hint, "properties": self.properties,
                "runtime_precisions": self.runtime_precisions, "execution_precision": self.execution_precision,
                "threads_requested": self.threads_requested, "threads_in_force": self.threads_in_force,
                "static_batch": self.batch, "compile_ms": round(self.compile_ms, 1), "note": self.note}


def compile_ir(xml_path: str | os.PathLike, *, threads: int | None, precision: str = "fp32",
               batch: int | None = None, pin: bool = True, verify: bool = True,
               extra: dict | None = None, data: tuple[bytes, bytes] | None = None) -> CompiledIR:
    """Compile ``xml_path`` for the CPU at ``threads`` threads and ``precision`` (module docstring).

    ``verify`` checks the ``.bin`` against the sha256 the ``.xml`` records first. ``batch``
    compiles a static batch size (benchmarks use 1). ``extra`` adds plugin properties (they win).
    ``data``: the ``(.xml, .bin)`` bytes already verified by the caller (drift_edge.artifacts): the
    model is read from them, so what runs is exactly what was hashed.
    Raises ``Unsupported`` where OpenVINO or the precision cannot run here."""
    import time
    xml_path = Path(xml_path)
    c = core()
    ir_prec, ir_inf = _ir_precision(xml_path)
    hint, note = resolve_hint(precision, ir_prec, ir_inf)
    if verify:
        from .ir import verify_ir_weights
        verify_ir_weights(xml_path)
    cfg = {**latency_config(threads, pin=pin), "INFERENCE_PRECISION_HINT": hint, **(extra or {})}
    t0 = time.perf_counter()
    try:
        if data is not None:
            import openvino as ov
            model = c.read_model(data[0].decode("utf-8"), ov.Tensor(np.frombuffer(data[1], dtype=np.uint8)))
        else:
            model = c.read_model(str(xml_path))
    except Exception as e:  # noqa: BLE001
        raise BadInput(f"{xml_path}: OpenVINO cannot read it: {reason_of(e)}") from None
    as_read = model
    if batch is not None:
        import openvino as ov
        as_read = model.clone()
        shape = list(model.input(0).get_partial_shape())
        shape[0] = ov.Dimension(int(batch))
        model.reshape({0: ov.PartialShape(shape)})
    try:
        compiled = c.compile_model(model, DEVICE, cfg)
    except Exception as e:  # noqa: BLE001
        raise Unsupported(f"OpenVINO cannot compile {xml_path.name} for the CPU with {cfg}: "
                          f"{reason_of(e)}") from None
    compile_ms = (time.perf_counter() - t0) * 1e3
    props = read_back(compiled)
    rt = runtime_precisions(compiled)
    if threads is not None and props.get("INFERENCE_NUM_THREADS") not in (None, int(threads)):
        note = ((note + "; ") if note else "") + (f"asked for {threads} threads, the plugin runs "
                                                  f"{props['INFERENCE_NUM_THREADS']}")
    return CompiledIR(path=xml_path, precision=precision, hint=hint, config={k: _readable(v) for k, v in cfg.items()},
                      properties=props, runtime_precisions=rt, execution_precision=execution_precision(rt),
                      threads_requested=threads, batch=batch, compile_ms=compile_ms, note=note,
                      _compiled=compiled, _request=compiled.create_infer_request(), _model=as_read, _cfg=cfg)
