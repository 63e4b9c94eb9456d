"""One package per runtime, behind one :class:`~drift_edge.backends.base.Backend` protocol.

``drift_edge.backends.<runtime>`` holds what is particular to that runtime: its ``session`` (the
one way to open and run an artifact, which deploy, bench, export validation and int8 evaluation
all use), its ``build`` (the :class:`~drift_edge.backends.base.Builder` verbs ``export_arch`` calls
for every backend alike: fp32 export, embedded metadata, file session, int8 along the one ladder,
with the int8 orchestration of that runtime beside it: ``int8.py``, ONNX Runtime's and
TorchScript's ``onnxruntime/variants.py``), its ``export`` (the fp32 file), its ``quantize`` (one int8 build from explicit settings:
calibration, activation/weight types, per-channel, ``reduce_range``, scopes kept in float; it
measures and judges nothing: the ladder above does) and its census, and for OpenVINO and pt2 the
runtime's own files (IR reading and compilation; the ``.pt2`` loader). The registry
(:func:`~drift_edge.backends.registry.get`) imports a backend only when an artifact needs it.

What several runtimes' builds share sits beside them, importing no runtime at import time:
``calibration`` (calibration samples and methods, the float front end; numpy only),
``onnx_graph`` (ONNX nodes as module scopes, the int8 MAC census of an ONNX graph; onnx only) and
``torch_macs`` (MACs per module of a float PyTorch model).

    onnxruntime/  torchscript/  openvino/  pt2/  executorch/  torch_eager/
    base.py  registry.py  calibration.py  onnx_graph.py  torch_macs.py
"""
from ..batching import run_batched
from .base import MAX_THREADS, Backend, Session, check_threads, thread_limit, torch_call
from .registry import get, open_session, register, runtimes

__all__ = ["MAX_THREADS", "Backend", "Session", "check_threads", "get", "open_session", "register", "run_batched",
           "runtimes", "thread_limit", "torch_call"]
