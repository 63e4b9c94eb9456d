"""Where a large generated array lives: anonymous memory when small, above that an unnamed
temporary file whose blocks are reserved before the array is handed out.

A file-backed array written into a sparse file dies with SIGBUS (exit 135, no message) the
moment the temporary folder runs out of room, which a small ``/tmp`` (a tmpfs, a container's
overlay) does on the edge preset's held-out side (793 MB). Reserving the blocks first turns
that into an ``OSError`` at allocation time: the array then lives in memory when the host has
the room, and otherwise the work stops before it starts, naming TMPDIR and the size needed."""
from __future__ import annotations

import errno
import os
import tempfile

import numpy as np

from ..errors import BadInput

#: a generated array larger than this lives in an anonymous temporary file (np.memmap) instead of
#: anonymous memory: the held-out side of the edge preset (2016 x 6 x 128 x 128 float32, 793 MB)
#: is then paged by the OS like any file, and generation holds one chunk (144 samples) at a time
IN_MEMORY_BYTES = 256 << 20

#: reserving by writing zeros (where the OS has no posix_fallocate) goes this many bytes at a time
_ZERO_CHUNK = 16 << 20


def _mib(nbytes: int) -> str:
    return f"{nbytes / (1 << 20):,.0f} MiB"


def reserve(fd: int, nbytes: int) -> None:
    """Allocate the first ``nbytes`` of the file ``fd`` on its storage (OSError, e.g. ENOSPC,
    when there is no room), so that writing through a memory map of it cannot fault later."""
    if hasattr(os, "posix_fallocate"):
        os.posix_fallocate(fd, 0, nbytes)
        return
    zeros = bytes(min(_ZERO_CHUNK, nbytes))
    left = nbytes
    while left:
        left -= os.write(fd, zeros[:min(left, len(zeros))])


def available_memory() -> int | None:
    """Bytes of memory the kernel says can be given to a new allocation without swapping
    (``MemAvailable`` of /proc/meminfo), or None where the OS does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _in_memory(shape, dtype, nbytes: int, why: OSError) -> np.ndarray:
    """The array in anonymous memory when the host has room for it; BadInput otherwise (the
    temporary folder had none either: ``why``)."""
    avail = available_memory()
    if avail is None or nbytes <= avail:
        return np.empty(shape, dtype)
    tmp = tempfile.gettempdir()
    reason = why.strerror or errno.errorcode.get(why.errno or 0, type(why).__name__)
    raise BadInput(f"no room for a {_mib(nbytes)} generated array: the temporary folder {tmp} refused it ({reason}) "
                   f"and memory has {_mib(avail)} available; set TMPDIR to a folder with {_mib(nbytes)} free "
                   "(or use a smaller preset)")


def allocate(shape, dtype=np.float32) -> np.ndarray:
    """An uninitialised array of ``shape``: in memory up to :data:`IN_MEMORY_BYTES`, above that
    backed by an unnamed temporary file whose space is reserved first (the file is removed by
    the OS when the array is freed). Where the temporary folder cannot hold it (no folder, full,
    too small) the array lives in memory if the host has that much available, else BadInput
    naming TMPDIR and the size; nothing is left behind either way."""
    shape = tuple(int(v) for v in shape)
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if nbytes <= IN_MEMORY_BYTES:
        return np.empty(shape, dtype)
    try:
        f = tempfile.TemporaryFile(prefix="drift-edge-scenes-")
    except OSError as e:
        return _in_memory(shape, dtype, nbytes, e)
    try:
        reserve(f.fileno(), nbytes)
        return np.memmap(f, dtype=dtype, mode="w+", shape=shape)
    except OSError as e:
        f.close()
        return _in_memory(shape, dtype, nbytes, e)
