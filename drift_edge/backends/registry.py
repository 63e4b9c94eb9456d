"""Runtime name -> its backend module, imported on first use (the deploy path of ONNX Runtime
never imports torch, and OpenVINO is imported only for an OpenVINO artifact). The names and
module paths are :mod:`drift_edge.catalog`'s (built-in backends and plugins)."""
from __future__ import annotations

import importlib

from .. import catalog
from ..errors import BadInput
from .base import Backend, Session, check_threads


def register(runtime: str, module: str, **info) -> None:
    """Map ``runtime`` to ``module`` (a dotted path, imported lazily); a name taken twice raises.
    ``info``: the other fields of :class:`drift_edge.catalog.BackendInfo` (precisions, label,
    suffixes, format, ...)."""
    info.setdefault("precisions", ("fp32",))
    info.setdefault("label", runtime)
    catalog.register(catalog.BackendInfo(runtime, module, **info))


def runtimes() -> tuple[str, ...]:
    return catalog.runtimes()


def get(runtime: str) -> Backend:
    """The backend of ``runtime``; BadInput for a name no backend has."""
    found = catalog.info(runtime)
    if found is None:
        raise BadInput(f"runtime {runtime!r} cannot be loaded by this drift-edge "
                       f"(known: {', '.join(catalog.runtimes())})")
    return importlib.import_module(found.module)


def open_session(art, *, threads: int | None = None, spin: bool = True) -> Session:
    """The session of a verified artifact, through its runtime's backend, with the thread count
    checked and recorded (``info["threads_requested"]``)."""
    threads = check_threads(threads)
    if catalog.info(art.runtime) is None:
        raise BadInput(f"{art.path}: runtime {art.runtime!r} cannot be loaded by this drift-edge")
    session = get(art.runtime).open_artifact(art, threads, spin)
    session.info.setdefault("runtime", art.runtime)
    session.info["threads_requested"] = threads
    return session
