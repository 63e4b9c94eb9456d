"""Exceptions that map to the toolkit's exit codes (README, "Commands"):

- 0 success;
- 1 a check, tolerance or budget failed (:class:`CheckFailed`), and nothing else;
- 2 bad input or usage (:class:`BadInput`, argparse errors, and the OS errors of a bad path in
  :data:`PATH_ERRORS`): one line on stderr saying what is wrong and how to fix it;
- 3 an internal error (any other exception): a bug, printed with its traceback;
- 130 interrupted (Ctrl-C).

``drift_edge.cli.main`` reads the ``exit_code`` attribute of these classes; nothing else
hard-codes the numbers.
"""
from __future__ import annotations

import errno

EXIT_OK = 0
EXIT_INTERRUPTED = 130


class DriftEdgeError(Exception):
    """Base of the toolkit's own exceptions; an unclassified one is a bug (exit 3)."""
    exit_code = 3


class BadInput(DriftEdgeError, ValueError):
    """Bad user input (file, flag, profile, checkpoint, output path): exit code 2, one-line message
    that says what is wrong and how to fix it."""
    exit_code = 2


class CheckFailed(DriftEdgeError, RuntimeError):
    """A validation, tolerance or budget check failed: exit code 1."""
    exit_code = 1


class InternalError(DriftEdgeError, RuntimeError):
    """A bug: exit code 3, with the traceback. Any exception that is neither BadInput, CheckFailed
    nor a bad-path OS error is treated the same way."""
    exit_code = 3


# OS errors that mean "the path the user gave is wrong": exit 2, naming the path.
PATH_ERRORS = (FileNotFoundError, NotADirectoryError, IsADirectoryError, FileExistsError, PermissionError)
# other OS errors caused by where the user pointed the tool (read-only or full disk, a name
# too long, a symlink loop): also exit 2, not a bug.
PATH_ERRNOS = frozenset(getattr(errno, n) for n in ("EROFS", "ENOSPC", "EDQUOT", "ENAMETOOLONG", "ELOOP")
                        if hasattr(errno, n))

_PATH_HINTS = {
    FileNotFoundError: "no such file or folder; check the path",
    NotADirectoryError: "a part of this path is a file, not a folder; choose a path inside a folder",
    IsADirectoryError: "is a folder where a file was expected; give a file path",
    FileExistsError: "already exists and is in the way (a file where a folder is needed?); choose another path",
    PermissionError: "permission denied; choose a path you may read and write",
}


#: errors of the storage itself (full, failing or read-only disk): never a variant's failure, never a
#: reason to try another exporter; the work stops, naming the path and the errno
STORAGE_ERRNOS = frozenset(getattr(errno, n) for n in ("ENOSPC", "EDQUOT", "EIO", "EROFS", "EFBIG")
                           if hasattr(errno, n))
_STORAGE_TEXT = {"No space left on device": "ENOSPC", "Disk quota exceeded": "EDQUOT", "Input/output error": "EIO",
                 "Read-only file system": "EROFS", "File too large": "EFBIG"}


class StorageError(BadInput):
    """The disk failed under a write (full, read-only, I/O error): exit 2 naming the path and the
    errno. Raised in place of whatever exception a library wrapped it in."""


def storage_error(e: BaseException) -> OSError | None:
    """The storage failure behind ``e`` (itself, its cause or context chain, or a library's
    message that carries the OS error text, as torch's and onnx's do), or None."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in STORAGE_ERRNOS:
            return e
        text = str(e)
        for msg, name in _STORAGE_TEXT.items():
            if msg in text:
                return OSError(getattr(errno, name), msg)
        e = e.__cause__ or e.__context__
    return None


def storage_message(e: OSError, final, staging=None) -> str:
    """One line: the output the user asked for (``final``; a file written in its ``staging``
    folder is named by its own name inside ``final``, never by a temporary path), the OS error and
    its errno name, and what to do."""
    import os
    name = errno.errorcode.get(e.errno, str(e.errno))
    where = str(final)
    if e.filename:
        f = str(e.filename)
        inside = staging is not None and os.path.abspath(f).startswith(os.path.abspath(str(staging)) + os.sep)
        where = os.path.join(str(final), os.path.basename(f)) if inside else f
    return (f"cannot write {where}: {e.strerror or e} ({name}); free space or choose another location; "
            "nothing that existed before was replaced")


#: lines of a runtime's message that say where, not what: OpenVINO's "Exception from
#: src/inference/src/cpp/core.cpp:105:" and "Check '...' failed at ...", empty lines
_LOCATION = __import__("re").compile(r"^\s*(Exception from \S+:\d+:?\s*$|Check '.*' failed at \S+|$)")


def reason_line(e: BaseException, limit: int = 300) -> str:
    """The line of an exception's message that gives the reason: the first one that is not a
    source location (OpenVINO puts ``core.cpp:105:`` first), cut at ``limit`` characters."""
    lines = str(e).strip().splitlines()
    for line in lines:
        if not _LOCATION.match(line):
            return line.strip()[:limit]
    return (lines[0].strip() if lines else type(e).__name__)[:limit]


def reported_bad_input(error) -> bool:
    """Whether an error a worker process reported (``"<Type>: <message>"``, as the bench and profile
    workers format an exception) was bad input: a runtime this host cannot use, an artifact it
    cannot load. When every variant failed that way, the command exits 2, not 3."""
    return str(error or "").startswith((f"{BadInput.__name__}:", f"{StorageError.__name__}:"))


def is_path_error(e: BaseException) -> bool:
    return isinstance(e, PATH_ERRORS) or (isinstance(e, OSError) and e.errno in PATH_ERRNOS)


def path_error_message(e: OSError) -> str:
    """One line for an OS error of a bad path: the path(s) and what to do."""
    where = " -> ".join(str(p) for p in (e.filename, e.filename2) if p is not None) or "(unknown path)"
    hint = next((h for cls, h in _PATH_HINTS.items() if isinstance(e, cls)), None)
    if hint is None:
        hint = f"{e.strerror or type(e).__name__}; choose another path"
    return f"{where}: {hint} ({type(e).__name__})"
