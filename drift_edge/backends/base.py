"""What every backend shares: the :class:`Session` it opens, the :class:`Backend` protocol a
runtime package satisfies, thread-count checks and batched running. numpy and the standard
library only: importing this (and the registry) imports no runtime."""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import BadInput
from ..hostinfo import MAX_THREADS, usable_cores

if TYPE_CHECKING:
    from ..artifacts import Artifact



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


class Builder(Protocol):
    """How a runtime is built, as the module ``drift_edge.catalog.BackendInfo.builder`` names
    (``drift_edge.backends.<runtime>.build``; a plugin's one module): what ``export_arch`` calls
    for every backend of the catalog the export asks for, the same way for each.

    - ``export_fp32(job, path) -> dict``: write the fp32 artifact at ``path`` (the backend's
      ``artifacts["fp32"]`` name in ``job.stage``) and return the record's own fields; a host
      that cannot build it returns ``status: "skipped"`` (``reason``) or ``"failed"``
      (``error``) and writes no file;
    - ``read_metadata(path) -> str``: the drift-edge metadata embedded in the file (the export
      refuses a file that lost it);
    - ``file_session(path, threads=None) -> Session``: the file opened with the options
      ``open_artifact`` deploys with, through which the export validates it against eager;
    - ``int8(job) -> list[dict]`` or ``int8 = None`` (no int8): the int8 records of the export's
      modes, each built one attempt at a time and climbed along the one ladder
      (``drift_edge.quantize.ladder.run_ladder``) over the stages this runtime has;
    - optionally ``fp32(job) -> list[dict]``: a backend whose float artifacts are derived from
      another format's (OpenVINO's IR from the validated ONNX; its bf16 compile of the same IR)
      builds and validates them itself, in place of ``export_fp32``;
    - optionally ``describe(path) -> dict``: fields every record of a file of it carries
      (ONNX Runtime: ``external_data``).
    """
    RUNTIME: str

    def export_fp32(self, job: ExportJob, path: Path) -> dict: ...

    def read_metadata(self, path) -> str: ...

    def file_session(self, path, threads: int | None = None) -> Session: ...


@dataclass(frozen=True, eq=False)
class ExportJob:
    """One architecture's export as every backend's build sees it (frozen: no backend changes
    what another reads). ``stage``: the staging folder the artifacts are written to;
    ``metadata``/``metadata_json``: the fp32 metadata embedded in every file; ``val_x``/
    ``val_ref``/``val_names``: the validation inputs (``n_cases`` edge cases first, then the
    held-out samples) and their eager fp32 logits; ``eval_y`` the held-out labels (None: agreement
    only); ``tolerance`` the fp32 parity tolerance; ``parity_subset`` the held-out indices the
    fp32 artifacts are validated on (None: all); ``calib_x``/``calib_y`` the calibration samples
    (train split); ``control`` the accuracy-control split ``(x, y)`` or None; ``modes`` the int8
    modes asked for; ``formats`` the formats asked for; ``options`` per-format knobs (``opset``,
    ``ort_activation``); ``memo``: what one phase of a backend hands its next (OpenVINO's
    converted IR), private to that backend."""
    arch: str
    preset: str
    stage: Path
    model: Any
    example: Any
    metadata: Mapping
    metadata_json: str
    weights: str
    val_x: np.ndarray
    val_ref: np.ndarray
    val_names: list
    n_cases: int
    eval_y: np.ndarray | None
    num_classes: int
    tolerance: Mapping
    parity_subset: np.ndarray | None = None
    calib_x: np.ndarray | None = None
    calib_y: np.ndarray | None = None
    control: tuple | None = None
    modes: tuple[str, ...] = ()
    formats: tuple[str, ...] = ()
    options: Mapping = field(default_factory=dict)
    progress: bool = True
    say: Callable[[str], None] = print
    memo: dict = field(default_factory=dict)

    @property
    def trained(self) -> bool:
        """Trained weights with labels: accuracies are measured and judged."""
        return self.weights == "trained" and self.eval_y is not None

    @property
    def eval_x(self) -> np.ndarray:
        """The held-out samples (the validation inputs past the edge cases)."""
        return self.val_x[self.n_cases:]

    def option(self, name: str, default=None):
        return self.options.get(name, default)


def thread_limit() -> int:
    """The largest thread count accepted: 4x the usable cores, at least 16 (so a 1-16 sweep runs,
    oversubscribed, on any host), at most :data:`MAX_THREADS`."""
    return min(MAX_THREADS, max(16, 4 * usable_cores()))


def check_threads(threads, what: str = "threads") -> int | None:
    """``None`` (the runtime's default) or a positive int not above :func:`thread_limit`."""
    if threads is None:
        return None
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
        raise BadInput(f"{what} must be a positive integer, got {threads!r}")
    limit = thread_limit()
    if not 1 <= int(threads) <= limit:
        raise BadInput(f"{what} {threads} is outside 1..{limit} (4x the {usable_cores()} usable cores, "
                       f"at least 16, at most {MAX_THREADS})")
    return int(threads)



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
