"""One package per runtime, behind one :class:`~drift_edge.backends.base.Backend` protocol.

``drift_edge.backends.<runtime>`` holds what is particular to that runtime; today its
``session`` (the one way to open and run an artifact, which deploy, bench, export validation and
int8 evaluation all use) and, for OpenVINO and pt2, the runtime's own files (IR reading and
compilation, the executed-graph census; the ``.pt2`` loader). The registry
(:func:`~drift_edge.backends.registry.get`) imports a backend only when an artifact needs it.

    onnxruntime/  torchscript/  openvino/  pt2/  torch_eager/
"""
from .base import MAX_THREADS, Backend, Session, check_threads, run_batched, thread_limit, torch_call
from .registry import get, open_session, register, runtimes

__all__ = ["MAX_THREADS", "Backend", "Session", "check_threads", "get", "open_session", "register", "run_batched",
           "runtimes", "thread_limit", "torch_call"]
