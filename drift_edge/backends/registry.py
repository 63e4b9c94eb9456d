"""Runtime name -> its backend module, imported on first use (the deploy path of ONNX Runtime
never imports torch, and OpenVINO is imported only for an OpenVINO artifact)."""
from __future__ import annotations

import importlib

from ..errors import BadInput
from .base import Backend, Session, check_threads

#: ``runtime`` (manifest name) -> the module that opens it; ``torch`` is eager PyTorch from the
#: export's checkpoint, the reference every artifact is compared with
_MODULES: dict[str, str] = {}


def register(runtime: str, module: str) -> None:
    """Map ``runtime`` to ``module`` (a dotted path, imported lazily); a name taken twice raises."""
    if runtime in _MODULES:
        raise ValueError(f"backend {runtime!r} is already registered ({_MODULES[runtime]})")
    _MODULES[runtime] = module


for _runtime, _package in (("onnxruntime", "onnxruntime"), ("torchscript", "torchscript"), ("openvino", "openvino"),
                           ("pt2", "pt2"), ("torch", "torch_eager")):
    register(_runtime, f"drift_edge.backends.{_package}.session")


def runtimes() -> tuple[str, ...]:
    return tuple(_MODULES)


def get(runtime: str) -> Backend:
    """The backend of ``runtime``; BadInput for a name no backend has."""
    path = _MODULES.get(runtime)
    if path is None:
        raise BadInput(f"runtime {runtime!r} cannot be loaded by this drift-edge (known: {', '.join(_MODULES)})")
    return importlib.import_module(path)


def open_session(art, *, threads: int | None = None, spin: bool = True) -> Session:
    """The session of a verified artifact, through its runtime's backend, with the thread count
    checked and recorded (``info["threads_requested"]``)."""
    threads = check_threads(threads)
    if art.runtime not in _MODULES:
        raise BadInput(f"{art.path}: runtime {art.runtime!r} cannot be loaded by this drift-edge")
    session = get(art.runtime).open_artifact(art, threads, spin)
    session.info.setdefault("runtime", art.runtime)
    session.info["threads_requested"] = threads
    return session
