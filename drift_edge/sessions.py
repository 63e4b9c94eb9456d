"""One way to run a verified artifact: a session per runtime, with its thread settings read back.

:func:`open_session` is what ``drift_edge.runtime.load`` deploys and what the bench worker times,
so the session options are defined once (:func:`ort_session_options`) and a latency measured by
``drift-edge bench`` is the latency of what a robot runs. Each runtime is imported lazily and only
for the artifact that needs it (an ONNX artifact never imports torch).
"""
from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .artifacts import ONNX_METADATA_KEY, TS_EXTRA_FILE, Artifact, check_external_data, load_onnx_proto
from .errors import BadInput, reason_line
from .telemetry import disable_telemetry

__all__ = ["Session", "check_threads", "open_session", "ort_file_session", "ort_session_options", "thread_limit"]

#: hard ceiling on a thread count, whatever the host
MAX_THREADS = 256


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def thread_limit() -> int:
    """The largest thread count accepted: 4x the usable cores, at least 16 (so a 1-16 sweep runs,
    oversubscribed, on any host), at most :data:`MAX_THREADS`."""
    return min(MAX_THREADS, max(16, 4 * _usable_cores()))


def check_threads(threads, what: str = "threads") -> int | None:
    """``None`` (the runtime's default) or a positive int not above :func:`thread_limit`."""
    if threads is None:
        return None
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
        raise BadInput(f"{what} must be a positive integer, got {threads!r}")
    limit = thread_limit()
    if not 1 <= int(threads) <= limit:
        raise BadInput(f"{what} {threads} is outside 1..{limit} (4x the {_usable_cores()} usable cores, "
                       f"at least 16, at most {MAX_THREADS})")
    return int(threads)


@dataclass
class Session:
    """``run(x)``: float32 ``[N, B, H, W]`` -> logits ``[N, C]``, nothing else (no checks)."""
    run: Callable[[np.ndarray], np.ndarray]
    info: dict = field(default_factory=dict)


def open_session(art: Artifact, *, threads: int | None = None, spin: bool = True) -> Session:
    threads = check_threads(threads)
    opener = _OPENERS.get(art.runtime)
    if opener is None:
        raise BadInput(f"{art.path}: runtime {art.runtime!r} cannot be loaded by this drift-edge")
    session = opener(art, threads, spin)
    session.info.setdefault("runtime", art.runtime)
    session.info["threads_requested"] = threads
    return session


# ---------------------------------------------------------------- ONNX Runtime
def ort_session_options(threads: int | None, spin: bool = True):
    """The session options of every ONNX Runtime session drift-edge opens: ``threads`` intra-op
    threads (ORT's default, all cores, when None), one inter-op thread, sequential execution, all
    graph optimisations, intra-op spinning on or off."""
    import onnxruntime as ort
    so = ort.SessionOptions()
    if threads:
        so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "1" if spin else "0")
    return so


#: graph optimisation levels a census may ask for (what deploys is "all")
ORT_LEVELS = ("all", "extended")


def ort_file_session(model, threads: int | None = None, *, spin: bool = True, optimized_to=None,
                     level: str = "all", quiet: bool = False):
    """An ONNX Runtime CPU session on ``model`` (a path or the model's bytes) with the session
    options that deploy (:func:`ort_session_options`): what export validation, the int8
    evaluation, the activation choice and the optimised-graph census open on a file that is not
    in a manifest yet, so that what they measure is what :func:`open_session` runs.
    ``optimized_to``: also save the optimised graph there; ``level``: ``"extended"`` for a census
    of what the layout passes add; ``quiet``: ORT's warnings off (it warns that a saved "all"
    graph is host-specific, which is the point of saving it)."""
    disable_telemetry()
    import onnxruntime as ort
    if level not in ORT_LEVELS:
        raise ValueError(f"level must be one of {ORT_LEVELS}, got {level!r}")
    so = ort_session_options(threads, spin)
    if level == "extended":
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    if optimized_to is not None:
        so.optimized_model_filepath = str(optimized_to)
    if quiet:
        so.log_severity_level = 3
    src = model if isinstance(model, (bytes, bytearray)) else str(model)
    return ort.InferenceSession(src, sess_options=so, providers=["CPUExecutionProvider"])


def _onnxruntime(art: Artifact, threads, spin) -> Session:
    disable_telemetry()   # ONNX Runtime's own telemetry reads it when its environment is created
    import onnxruntime as ort
    data = art.read_verified()
    rec = art.record or {}
    external = rec.get("external_data")
    if external is None:   # not recorded by the exporter (or a bare file): look inside
        external = check_external_data(art.path, load_onnx_proto(art.path, data))
    if external:
        raise BadInput(f"{art.path}: ONNX external data ({', '.join(external)}) is not loaded by drift-edge; "
                       "export without external data (models under 2 GB never need it)")
    try:
        sess = ort.InferenceSession(data, sess_options=ort_session_options(threads, spin),
                                    providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - ORT raises its own Fail/InvalidGraph types
        raise BadInput(f"{art.path}: ONNX Runtime cannot load it: {reason_line(e)}") from None
    del data
    inputs = sess.get_inputs()
    if len(inputs) != 1:
        raise BadInput(f"{art.path}: expected one input, the model has {len(inputs)}")
    name, out = inputs[0].name, sess.get_outputs()[0].name
    opts = sess.get_session_options()
    info = {"threads_in_force": opts.intra_op_num_threads or None, "interop_threads": opts.inter_op_num_threads,
            "spinning": opts.get_session_config_entry("session.intra_op.allow_spinning") == "1",
            "providers": sess.get_providers(), "execution_precision": art.precision,
            "input_shape": list(inputs[0].shape),
            "embedded_metadata": sess.get_modelmeta().custom_metadata_map.get(ONNX_METADATA_KEY)}

    def run(x):
        return sess.run([out], {name: x})[0]
    return Session(run, info)


# ---------------------------------------------------------------- TorchScript
def _torchscript(art: Artifact, threads, spin) -> Session:
    import torch
    data = art.read_verified()
    extra = {TS_EXTRA_FILE: ""}
    try:
        module = torch.jit.load(io.BytesIO(data), map_location="cpu", _extra_files=extra)
    except Exception as e:  # noqa: BLE001 - RuntimeError on corrupt archives
        raise BadInput(f"{art.path}: TorchScript cannot load it: {reason_line(e)}") from None
    del data
    module.eval()
    run = _torch_call(module, threads)
    return Session(run, {"threads_in_force": threads or torch.get_num_threads(),
                         "interop_threads": torch.get_num_interop_threads(), "execution_precision": art.precision,
                         "embedded_metadata": _text(extra[TS_EXTRA_FILE])})


def _text(raw) -> str | None:
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).decode("utf-8", errors="replace")
    return raw or None


def _torch_call(module, threads: int | None) -> Callable:
    """Call ``module`` with ``threads`` intra-op threads without changing the caller's setting for
    good: the global count is set for the call and restored after it (a no-op when it already is
    ``threads``, as in a bench worker, which sets it once at start)."""
    import torch

    def run(x):
        prev = torch.get_num_threads()
        if threads and prev != threads:
            torch.set_num_threads(threads)
        try:
            with torch.inference_mode():
                return module(torch.from_numpy(x)).numpy()
        finally:
            if threads and prev != threads:
                torch.set_num_threads(prev)
    return run


# ---------------------------------------------------------------- OpenVINO
def _openvino(art: Artifact, threads, spin) -> Session:
    """The IR compiled for CPU with the record's precision (``fp32`` is the f32 hint, never the
    host default; ``bf16`` records point at the same ``model.xml``), latency hint, one stream and
    ``threads`` inference threads, read back from the compiled model. ``spin`` does not apply."""
    disable_telemetry()
    from .ov.compiled import compile_ir
    try:
        data = (art.read_verified(), art.read_companion(0)) if art.verified else None
        c = compile_ir(art.path, threads=threads, precision=art.precision, batch=1, verify=not art.verified,
                       data=data)
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - OpenVINO raises its own RuntimeError types
        raise BadInput(f"{art.path}: OpenVINO cannot compile it: {reason_line(e)}") from None
    rec = c.record()
    return Session(c, {"threads_in_force": c.threads_in_force, "execution_precision": c.execution_precision,
                       "openvino": rec, "input_shape": c.input_shape()})


# ---------------------------------------------------------------- AOTInductor (.pt2)
def _pt2(art: Artifact, threads, spin) -> Session:
    """An AOTInductor package loaded from its verified bytes (torch only, no compiler); the thread
    count is set around each call and restored (:mod:`drift_edge.pt2_runtime`)."""
    from .pt2_runtime import load_pt2
    try:
        m = load_pt2(art.read_verified(), threads)
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001 - torch raises RuntimeError on a corrupt package
        raise BadInput(f"{art.path}: AOTInductor cannot load it: {reason_line(e)}") from None

    def run(x):
        return m(x)
    import torch
    return Session(run, {"threads_in_force": threads or torch.get_num_threads(),
                         "interop_threads": torch.get_num_interop_threads(), "execution_precision": art.precision,
                         "compiled_for_threads": m.compiled_for_threads, "cpu_isa": m.info.get("cpu_isa"),
                         "embedded_metadata": m.metadata_json})


_OPENERS = {"onnxruntime": _onnxruntime, "torchscript": _torchscript, "openvino": _openvino, "pt2": _pt2}
