"""The ExecuTorch backend's session: a ``.pte`` loaded from its verified bytes with
``executorch.runtime`` and run method by method; no drift-edge model or export code.

- **Metadata**: the drift-edge JSON is the program's constant method ``drift_edge_metadata``
  (``constant_methods`` of ``to_edge_transform_and_lower``: a string ``EValue`` in the
  flatbuffer). :func:`read_metadata` runs that method alone (the ``forward`` method, and so its
  XNNPACK delegate, is not initialised), so a file alone is enough to deploy.
- **Threads**: XNNPACK runs on ExecuTorch's process-wide pthreadpool, not torch's intra-op pool.
  The one Python handle on its size is the pybindings' ``_unsafe_reset_threadpool(n)`` (marked
  experimental in ``pybindings.pyi``), read back with ``_threadpool_get_thread_count()``. A
  session asked for ``threads`` sizes the pool when it opens and again before a call where
  another session changed it; ``info["threads_in_force"]`` is the pool's size as read back (None
  where this ExecuTorch has no way to read it). The portable kernels (what XNNPACK did not take)
  run single-threaded in the calling thread. ``threads=None`` leaves the pool as the runtime made it
  (one thread per core it detects).
- **Batch**: the program is exported for a fixed input shape (batch 1, as for a ``.pt2``); a batch of N
  runs as N calls. The input shape comes from the method's own meta and is checked before a
  call (``info["input_shape"]``, which ``runtime.load`` compares with the manifest).
- **Size**: bounded as a ``.pt2`` is (:func:`check_pte_size`), from the file's size and its first
  bytes before the rest is read: at most :data:`MAX_PTE_BYTES`, and no more than the program and
  segments its extended header declares (ExecuTorch ignores bytes appended after them, which
  would otherwise be read, hashed and loaded as a verified program).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...errors import BadInput, reason_line
from ..base import Session
from .availability import METADATA_METHOD

RUNTIME = "executorch"
PRECISIONS = ("fp32", "int8-static")
METHOD = "forward"
#: the largest .pte accepted, a .pt2's largest member (pt2.runtime.MAX_MEMBER_BYTES; the toolkit's
#: largest program, paper DRIFT fp32, is ~0.2 GB)
MAX_PTE_BYTES = 4 << 30
#: bytes a .pte may hold past the end its extended header declares: ExecuTorch writes none after
#: its last segment; one segment alignment of slack
PTE_SLACK = 4096
#: the head of a .pte that holds its extended header ("eh00" at byte 8: its length, program size,
#: segment base offset and, from ExecuTorch 1.0, the segment data size; little-endian)
PTE_HEAD = 64


# ---------------------------------------------------------------- size
def pte_extent(head: bytes) -> int | None:
    """The length of a ``.pte`` as its extended header declares it: the segments' end
    (``segment_base_offset + segment_data_size``), or the program's size where it has no segment;
    None where the header does not say (none, or one older than the segment data size)."""
    if len(head) < 40 or head[8:10] != b"eh" or int.from_bytes(head[12:16], "little") < 32:
        return None
    program, base, segments = (int.from_bytes(head[o:o + 8], "little") for o in (16, 24, 32))
    return base + segments if base else program


def check_pte_size(size: int, head: bytes, label: str) -> None:
    """Refuse (BadInput) a ``.pte`` of ``size`` bytes beginning with ``head`` that is larger than
    :data:`MAX_PTE_BYTES`, or not the length its extended header declares (data appended, or
    truncated), before the rest of it is read."""
    if size > MAX_PTE_BYTES:
        raise BadInput(f"{label}: {size:,} bytes, more than the {MAX_PTE_BYTES:,} a .pte may hold; "
                       "not a drift-edge program, refusing it")
    end = pte_extent(head)
    if end is not None and not end <= size <= end + PTE_SLACK:
        what = f"{size - end:,} bytes appended after them" if size > end else "truncated"
        raise BadInput(f"{label}: {size:,} bytes, but its header declares {end:,} (program and segments): "
                       f"{what}; refusing it, re-export the .pte")


def _head(path: Path, label: str) -> tuple[int, bytes]:
    """The size and first :data:`PTE_HEAD` bytes of a file, read from the one open file."""
    import os
    try:
        with open(path, "rb") as f:
            return os.fstat(f.fileno()).st_size, f.read(PTE_HEAD)
    except OSError as e:
        raise BadInput(f"{label}: cannot be read ({e.strerror or type(e).__name__})") from None


def _read_pte(path: Path, label: str) -> bytes:
    """A ``.pte``'s bytes, its size checked (:func:`check_pte_size`) before they are read, and
    the bytes read checked again (the file may have changed in between)."""
    check_pte_size(*_head(path, label), label)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise BadInput(f"{label}: cannot be read ({e.strerror or type(e).__name__})") from None
    check_pte_size(len(data), data[:PTE_HEAD], label)
    return data


# ---------------------------------------------------------------- threads
def _pool():
    from executorch.extension.pybindings import portable_lib
    return portable_lib


def pool_threads() -> int | None:
    """The size of ExecuTorch's threadpool (None where this ExecuTorch cannot say)."""
    get = getattr(_pool(), "_threadpool_get_thread_count", None)
    try:
        return int(get()) if get is not None else None
    except Exception:  # noqa: BLE001 - an experimental API: unknown, not a failure
        return None


def set_pool_threads(threads: int | None) -> int | None:
    """Size the pool to ``threads`` (None: leave it); the size in force, as read back."""
    if threads:
        now = pool_threads()
        reset = getattr(_pool(), "_unsafe_reset_threadpool", None)
        if now != int(threads) and reset is not None:
            reset(int(threads))
    return pool_threads()


# ---------------------------------------------------------------- program
def _program(data: bytes, label: str, etdump: bool = False):
    try:
        from executorch.runtime import Runtime
    except Exception as e:  # noqa: BLE001 - the optional extra is missing or broken
        from .availability import INSTALL_HINT
        raise BadInput(f"{label}: ExecuTorch is not usable here ({reason_line(e)}); {INSTALL_HINT}") from None
    try:
        return Runtime.get().load_program(data, enable_etdump=etdump)
    except Exception as e:  # noqa: BLE001 - the runtime raises RuntimeError on a corrupt program
        raise BadInput(f"{label}: ExecuTorch cannot load it as a program ({reason_line(e)}); "
                       "not a .pte, or a corrupt one") from None


def _metadata_of(program, label: str) -> str:
    if METADATA_METHOD not in program.method_names:
        raise BadInput(f"{label}: no embedded drift-edge metadata (no {METADATA_METHOD!r} method)")
    out = program.load_method(METADATA_METHOD).execute([])
    if len(out) != 1 or not isinstance(out[0], str):
        raise BadInput(f"{label}: its {METADATA_METHOD!r} method does not return the metadata string")
    return out[0]


def read_metadata(path) -> str:
    """The embedded drift-edge JSON (text) of a ``.pte``, its size checked first."""
    path = Path(path)
    data = _read_pte(path, str(path))
    return _metadata_of(_program(data, str(path)), str(path))


class PteModel:
    """A loaded ``.pte``: ``model(x)`` maps float32 numpy ``[N, B, H, W]`` to logits ``[N, C]``.
    ``etdump``: the program records ExecuTorch's event trace (the profiler's; :meth:`write_etdump`)."""

    def __init__(self, data: bytes, label: str, threads: int | None, etdump: bool = False):
        check_pte_size(len(data), data[:PTE_HEAD], label)
        self._data = data                    # the program reads from this buffer: keep it alive
        self.label = label
        self.threads = int(threads) if threads else None
        self._program = _program(data, label, etdump)
        self.metadata_json = _metadata_of(self._program, label)
        self.metadata = json.loads(self.metadata_json)
        if METHOD not in self._program.method_names:
            raise BadInput(f"{label}: no {METHOD!r} method")
        set_pool_threads(self.threads)       # before the delegate initialises (it takes the pool)
        try:
            self._method = self._program.load_method(METHOD)
        except Exception as e:  # noqa: BLE001 - a delegate blob XNNPACK refuses
            raise BadInput(f"{label}: ExecuTorch cannot initialise its {METHOD!r} method ({reason_line(e)})") from None
        meta = self._method.metadata
        sizes = list(meta.input_tensor_meta(0).sizes()) if meta.num_inputs() == 1 else []
        if len(sizes) != 4 or meta.num_outputs() != 1:
            raise BadInput(f"{label}: its {METHOD!r} method takes {meta.num_inputs()} inputs / gives "
                           f"{meta.num_outputs()} outputs; a drift-edge classifier takes [N, B, H, W] and gives logits")
        self.input_shape = [int(s) for s in sizes]
        self.info = {"runtime": RUNTIME, "threads_in_force": pool_threads(), "input_shape": list(self.input_shape),
                     "batch_range": [self.input_shape[0], self.input_shape[0]],
                     "threadpool": "executorch pthreadpool (pybindings _unsafe_reset_threadpool)",
                     "embedded_metadata": self.metadata_json}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        import torch
        x = np.ascontiguousarray(x, dtype=np.float32)
        b, chw = self.input_shape[0], tuple(self.input_shape[1:])
        if x.ndim != 4 or tuple(x.shape[1:]) != chw or len(x) % b:
            raise BadInput(f"{self.label}: the .pte takes [{b}*k, {', '.join(map(str, chw))}], got {list(x.shape)}")
        if self.threads:
            self.info["threads_in_force"] = set_pool_threads(self.threads)   # another session may have resized it
        outs = []
        for i in range(0, len(x), b):
            out = self._method.execute([torch.from_numpy(x[i:i + b])])
            outs.append(out[0].numpy().copy())     # the output lives in the method's planned memory
        return outs[0] if len(outs) == 1 else np.concatenate(outs, 0)

    def write_etdump(self, path) -> None:
        """Write the event trace of every call so far (a program opened with ``etdump=True``)."""
        prog = self._program._program
        if not prog.has_etdump():
            raise RuntimeError(f"{self.label}: opened without an event trace (etdump=False)")
        prog.write_etdump_result_to_file(str(path), str(Path(path).with_suffix(".debug.bin")))


def load_pte(source, threads: int | None = None, etdump: bool = False, label: str | None = None) -> PteModel:
    """A ``.pte`` from a path or its (verified) bytes; ``label``: the path messages name (the one
    the user gave, for bytes read from it)."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        return PteModel(bytes(source), label or "<bytes>", threads, etdump)
    path = Path(source)
    return PteModel(_read_pte(path, label or str(path)), label or str(path), threads, etdump)


def _session(m: PteModel, precision: str | None) -> Session:
    info = dict(m.info)
    info["execution_precision"] = precision
    s = Session(m, info)
    m.info = s.info                      # one dict: what a call reads back is what the session reports
    return s


def file_session(path, threads: int | None = None) -> Session:
    """The session of a ``.pte`` not yet in a manifest (export validation, int8 evaluation)."""
    m = load_pte(path, threads)
    return _session(m, m.metadata.get("precision"))


def open_artifact(art, threads: int | None = None, spin: bool = True, etdump: bool = False) -> Session:
    """A ``.pte`` loaded from its verified bytes; ``spin`` has no meaning for XNNPACK's pool;
    ``etdump``: the same session recording ExecuTorch's event trace (:mod:`.profile`). Its size is
    checked (:func:`check_pte_size`) before its bytes are read; messages name the path as given."""
    check_pte_size(*_head(art.path, art.shown), art.shown)
    return _session(load_pte(art.read_verified(), threads, etdump, label=art.shown), art.precision)
