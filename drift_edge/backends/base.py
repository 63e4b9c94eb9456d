"""What every backend shares: the :class:`Session` it opens, the :class:`Backend` protocol a
runtime package satisfies, thread-count checks and batched running. numpy and the standard
library only: importing this (and the registry) imports no runtime."""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..errors import BadInput

if TYPE_CHECKING:
    from ..artifacts import Artifact

#: hard ceiling on a thread count, whatever the host
MAX_THREADS = 256


@dataclass
class Session:
    """``run(x)``: float32 ``[N, B, H, W]`` -> logits ``[N, C]``, nothing else (no checks);
    ``info``: what the runtime reports of itself (threads in force, precision executed, ...)."""
    run: Callable[[np.ndarray], np.ndarray]
    info: dict = field(default_factory=dict)


class Backend(Protocol):
    """One runtime, as a module of ``drift_edge.backends.<runtime>.session`` (the registry maps
    the name to it and imports it on first use):

    - ``RUNTIME``: the manifest's ``runtime`` name; ``PRECISIONS``: what it can deploy;
    - ``open_artifact(art, threads, spin) -> Session``: THE way to run a verified artifact, which
      ``drift_edge.runtime.load`` deploys and the bench worker times; the same options serve the
      file sessions (``file_session``) that export validation and int8 evaluation open on an
      artifact not yet in a manifest, so parity and retention are measured through what deploys.
    """
    RUNTIME: str
    PRECISIONS: tuple[str, ...]

    def open_artifact(self, art: Artifact, threads: int | None, spin: bool) -> Session: ...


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


def run_batched(run: Callable[[np.ndarray], np.ndarray], x: np.ndarray, batch: int = 64) -> np.ndarray:
    """``run`` (a :class:`Session`'s, or any logits function) over ``x``, ``batch`` contiguous
    samples at a time, the float32 logits joined."""
    outs = [np.asarray(run(np.ascontiguousarray(x[i:i + batch])), dtype=np.float32) for i in range(0, len(x), batch)]
    return np.concatenate(outs, 0) if outs else np.zeros((0, 0), np.float32)


def torch_call(module, threads: int | None) -> Callable[[np.ndarray], np.ndarray]:
    """Call a torch ``module`` (eager, TorchScript) with ``threads`` intra-op threads without
    changing the caller's setting for good: the global count is set for the call and restored
    after it (a no-op when it already is ``threads``, as in a bench worker, which sets it once at
    start). Runs under inference mode; float32 logits out."""
    import torch

    def run(x):
        prev = torch.get_num_threads()
        if threads and prev != threads:
            torch.set_num_threads(threads)
        try:
            with torch.inference_mode():
                return module(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))).float().numpy()
        finally:
            if threads and prev != threads:
                torch.set_num_threads(prev)
    return run


@dataclass
class MacTally:
    """MAC-weighted int8 coverage of a graph's compute nodes, as every int8 census states it:
    ``add`` each compute node (``macs`` None: unknown, counted as 0 and named), then
    :meth:`coverage`."""
    total: int = 0
    int8: int = 0
    islands: list = field(default_factory=list)           # float compute nodes
    island_modules: list = field(default_factory=list)    # the module each came from
    unknown: list = field(default_factory=list)

    def add(self, node: str, module: str, macs: int | None, is_int: bool) -> None:
        if macs is None:
            self.unknown.append(node)
            macs = 0
        self.total += macs
        if is_int:
            self.int8 += macs
        else:
            self.islands.append(node)
            self.island_modules.append(module)

    def coverage(self) -> dict:
        return {"int8_mac_share": (self.int8 / self.total) if self.total else 0.0,
                "macs_total": int(self.total), "macs_int8": int(self.int8), "float_islands": self.islands,
                "float_island_modules": self.island_modules, "unknown_mac_nodes": self.unknown}


def text_of(raw) -> str | None:
    """Embedded metadata as text (runtimes hand it back as bytes or str)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).decode("utf-8", errors="replace")
    return raw or None
