"""Atomic file writes and hashing: nothing half-written is ever left behind.

Every rule of how drift-edge reads and writes a file lives here (regular files only and bounded
reads of inputs, atomic writes, the one permissions rule, output folders the tool owns and the
run lock), which is why it runs past 400 lines: those rules are audited in one read."""
from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path


#: the largest JSON or TOML document drift-edge reads (a paper export's manifest is ~100 kB, a
#: thread sweep's results a few MB)
MAX_DOC_BYTES = 64 << 20
#: deeper nesting than any document drift-edge writes (a manifest is ~6 deep)
MAX_DOC_DEPTH = 32


def read_text_file(path: str | os.PathLike, what: str, *, max_bytes: int = MAX_DOC_BYTES) -> str:
    """The UTF-8 text of a file the user gave, at most ``max_bytes`` read (a huge file is refused,
    not read to the end); only a regular file is read: a FIFO (which would block until somebody
    writes), a device (``/dev/zero``) or a socket is refused at once, from the opened file's own
    ``fstat``. BadInput naming ``what`` and the path otherwise."""
    import stat

    from .errors import BadInput
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise BadInput(f"{what} {path} is not a regular file (a FIFO, device or socket); give the file itself")
            raw = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise BadInput(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise BadInput(f"{what} {path} is a folder, expected a file") from None
    except OSError as e:
        raise BadInput(f"{what} {path} cannot be read ({e.strerror or type(e).__name__})") from None
    if len(raw) > max_bytes:
        raise BadInput(f"{what} {path} is larger than {max_bytes >> 20} MB; not a file drift-edge wrote")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{what} {path} is not UTF-8 text (byte {e.start}); not a file drift-edge wrote") from None


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(k)
        out[k] = v
    return out


class _Duplicate(ValueError):
    pass


def check_depth(obj, what: str, max_depth: int = MAX_DOC_DEPTH) -> None:
    """BadInput when ``obj`` nests deeper than ``max_depth`` (checked without recursion)."""
    from .errors import BadInput
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if d > max_depth:
            raise BadInput(f"{what} nests deeper than {max_depth} levels; not a file drift-edge wrote")
        if isinstance(o, dict):
            stack += [(v, d + 1) for v in o.values()]
        elif isinstance(o, list):
            stack += [(v, d + 1) for v in o]


def parse_json(text: str, what: str):
    """JSON text as drift-edge accepts it: no duplicate keys, no NaN/Infinity, bounded nesting;
    BadInput in one line otherwise."""
    from .errors import BadInput

    def no_constants(name):
        raise ValueError(f"{name} is not a number JSON allows")
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=no_constants)
    except _Duplicate as e:
        raise BadInput(f"{what} has the key {e.args[0]!r} twice in one object; not a file drift-edge wrote") from None
    except RecursionError:
        raise BadInput(f"{what} nests too deeply to read; not a file drift-edge wrote") from None
    except json.JSONDecodeError as e:
        raise BadInput(f"{what} is not valid JSON: {e.msg} at line {e.lineno}") from None
    except ValueError as e:
        raise BadInput(f"{what} is not valid JSON: {e}") from None
    check_depth(doc, what)
    return doc


def read_json_file(path: str | os.PathLike, what: str, *, max_bytes: int = MAX_DOC_BYTES):
    """:func:`read_text_file` then :func:`parse_json`."""
    return parse_json(read_text_file(path, what, max_bytes=max_bytes), f"{what} {path}")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def publish(*paths: str | os.PathLike, tree: bool = False) -> None:
    """Give files and folders the tool wrote the permissions a plain write would have given them
    (0666 / 0777 less the umask): mkstemp and mkdtemp make 0600 / 0700, and an export or a report
    is meant to be read, copied and deployed by others. ``tree``: each folder's contents too.
    The one place output permissions are set."""
    umask = _umask()
    for p in map(Path, paths):
        for q in ([p, *p.rglob("*")] if tree and p.is_dir() else [p]):
            os.chmod(q, (0o777 if q.is_dir() else 0o666) & ~umask)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        publish(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.filename in (None, tmp):    # name the file meant, never the temp file
            raise type(e)(e.errno, e.strerror, str(path)) from None
        raise
    from . import outputs
    if outputs.claimed(path):                 # an output check_output_file approved: enter it in the ledger
        outputs.written(path, hashlib.sha256(data).hexdigest())
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj) -> Path:
    """Standard JSON (no NaN or Infinity, which the readers refuse: a non-finite number is written
    as null, so a measurement that failed never reads as a number)."""
    try:
        text = json.dumps(obj, indent=2, sort_keys=False, default=_default, allow_nan=False)
    except ValueError:
        text = json.dumps(_finite(json.loads(json.dumps(obj, default=_default))), indent=2, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def write_results(doc, kind: str, preset: str, json_path=None, reports_dir=None) -> list[Path]:
    """A command's results: ``json_path`` when given, and under ``reports_dir`` (when given) a
    stamped ``<kind>-<preset>-<timestamp>-<pid>.json`` and ``latest-<kind>.json`` (two runs in the
    same microsecond never share a file: the process id too); each written atomically."""
    import datetime as _dt
    written = []
    if json_path:
        written.append(atomic_write_json(json_path, doc))
    if reports_dir:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
        rd = Path(reports_dir)
        written.append(atomic_write_json(rd / f"{kind}-{preset}-{stamp}-{os.getpid()}.json", doc))
        written.append(atomic_write_json(rd / f"latest-{kind}.json", doc))
    return written


def _finite(o):
    import math
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_finite(v) for v in o]
    return o


def _default(o):
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, (set, tuple)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --- output folders the tool creates and replaces ------------------------------------------
# Every folder drift-edge builds in a staging folder and swaps into place (exports/<preset>/<arch>/,
# reports/<name>/, explain's --out) carries MARKER, a small JSON file of its own. A folder is
# replaced only when it carries one (or is an export written before markers existed, or is empty):
# drift-edge never deletes a folder of somebody else's files unless told to with --force, and
# never deletes a plain file at all.

MARKER = ".drift-edge-output"
TOOL = "drift-edge"
_STAGING = ".staging-"
_OLD = ".old-"


def _marker_doc(kind: str) -> dict:
    import socket
    from datetime import datetime, timezone

    from . import __version__
    return {"tool": TOOL, "kind": kind, "version": __version__, "created": datetime.now(timezone.utc).isoformat(),
            "pid": os.getpid(), "host": socket.gethostname()}


def write_marker(folder: str | os.PathLike, kind: str = "output") -> Path:
    """Mark ``folder`` as written by drift-edge (``MARKER``: JSON tool, kind, version, created, pid, host)."""
    return atomic_write_json(Path(folder) / MARKER, _marker_doc(kind))


def read_marker(folder: str | os.PathLike) -> dict | None:
    """The marker of ``folder``, or None when it has none (or an unreadable or foreign one)."""
    p = Path(folder) / MARKER
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > 65536:
            return None
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("tool") == TOOL else None


def _legacy_ours(folder: Path) -> bool:
    """Folders written before markers existed: an export folder (its manifest.json says
    ``"tool": "drift-edge..."``) or a report folder (results.json names this very report, next
    to index.html and report.md)."""
    def doc(name):
        p = folder / name
        try:
            if p.is_symlink() or not p.is_file() or p.stat().st_size > 64 << 20:
                return None
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return d if isinstance(d, dict) else None

    m = doc("manifest.json")
    if m is not None and isinstance(m.get("tool"), str) and m["tool"].startswith(TOOL):
        return True
    if (folder / "index.html").is_file() and (folder / "report.md").is_file():
        r = doc("results.json")
        rep = r.get("report") if r else None
        if isinstance(rep, dict) and rep.get("name") == folder.name:
            return True
    return False


def is_tool_output(folder: str | os.PathLike) -> bool:
    """True when ``folder`` is a folder drift-edge wrote (its marker, or a legacy export/report)."""
    folder = Path(folder)
    if folder.is_symlink() or not folder.is_dir():
        return False
    return read_marker(folder) is not None or _legacy_ours(folder)


def _is_empty_dir(folder: Path) -> bool:
    try:
        with os.scandir(folder) as it:
            return next(it, None) is None
    except OSError:
        return False


def _refusal(final: Path, force: bool, flag: str) -> str | None:
    """Why ``final`` may not be (created or) replaced, or None when it may."""
    try:
        resolved = final.resolve()
        cwd = Path.cwd().resolve()
    except OSError as e:
        return f"output folder {final}: cannot be resolved ({e.strerror or type(e).__name__}); choose another {flag}"
    if resolved == Path(resolved.anchor) or resolved == cwd or resolved in cwd.parents or resolved == Path.home():
        return (f"output folder {final} is the current folder, one of its parents, the home folder or the root; "
                f"drift-edge replaces its output folder as a whole: choose a new folder with {flag}")
    if final.is_symlink():
        return (f"output folder {final} is a symbolic link; drift-edge does not replace links (even with --force): "
                f"choose another {flag} or remove the link yourself")
    if final.exists() and not final.is_dir():
        return (f"output folder {final} exists and is a file, not a folder; drift-edge never deletes a file it did "
                f"not write (even with --force): choose another {flag} or move the file away")
    for parent in final.parents:      # nearest existing ancestor must be a writable folder
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                return f"output folder {final}: {parent} is a file, not a folder; choose another {flag}"
            if not os.access(parent, os.W_OK | os.X_OK):
                return f"output folder {final}: {parent} is not writable; choose another {flag}"
            break
    if final.is_dir() and not force and not _is_empty_dir(final) and not is_tool_output(final):
        return (f"output folder {final} exists and was not written by drift-edge (no {MARKER} marker in it); "
                f"choose another {flag}, or pass --force to replace it and everything in it")
    return None


def check_output_dir(final: str | os.PathLike, *, force: bool = False, flag: str = "--out") -> Path:
    """Refuse (BadInput, exit 2) an output folder that :func:`replace_dir` would refuse, without
    doing any work, so a command can validate its outputs before it starts. Returns ``final``.

    Refused: a file or a symbolic link at ``final`` (even with ``force``: a file is never deleted),
    the current folder or one of its parents, a parent that is a file or not writable, and, unless
    ``force``, an existing non-empty folder that drift-edge did not write (no ``MARKER``; exports
    written by an older drift-edge, recognised by their manifest, count as drift-edge's)."""
    final = Path(final)
    why = _refusal(final, force, flag)
    if why:
        from .errors import BadInput
        raise BadInput(why)
    return final


def replace_dir(staging: Path, final: Path, *, force: bool = False, flag: str = "--out") -> None:
    """Swap a fully written staging directory into place; the old one survives any failure
    before the swap and is removed only after it. Refuses (BadInput) what
    :func:`check_output_dir` refuses, checked again at the swap (the folder may have changed
    since the command started); ``staging`` is then left for the caller to remove."""
    final = Path(final)
    check_output_dir(final, force=force, flag=flag)
    final.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}{_OLD}{os.getpid()}")
        if old.is_symlink() or old.exists():
            if old.is_symlink() or not old.is_dir():
                old.unlink()
            else:
                shutil.rmtree(old)
        os.replace(final, old)
    try:
        os.replace(staging, final)
    except BaseException:
        if old is not None:
            os.replace(old, final)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _pid_alive(pid) -> bool:
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return True            # unknown: assume alive, never remove
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:            # PermissionError: it exists, owned by someone else
        return True
    return True


def remove_stale_staging(final: str | os.PathLike) -> list[Path]:
    """Remove the staging (``.<name>.staging-*``) and swapped-out (``.<name>.old-<pid>``) folders
    next to ``final`` that an interrupted (e.g. SIGKILLed) drift-edge left behind: only those that
    carry drift-edge's marker, written on this host by a process that is no longer alive.
    Returns what was removed."""
    import socket

    final = Path(final)
    removed = []
    if not final.parent.is_dir():
        return removed
    host = socket.gethostname()
    for prefix in (f".{final.name}{_STAGING}", f".{final.name}{_OLD}"):
        for cand in final.parent.glob(f"{_glob_escape(prefix)}*"):
            if cand.is_symlink() or not cand.is_dir():
                continue
            m = read_marker(cand)
            if m is None or m.get("host") != host:
                continue
            pid = m.get("pid")
            if prefix.endswith(_OLD):
                tail = cand.name[len(prefix):]
                pid = int(tail) if tail.isdigit() else None   # the process that swapped it out
            if pid == os.getpid() or _pid_alive(pid):
                continue
            shutil.rmtree(cand, ignore_errors=True)
            if not cand.exists():
                removed.append(cand)
    return removed


def _glob_escape(s: str) -> str:
    import glob
    return glob.escape(s)


def missing_parents(path: str | os.PathLike) -> list[Path]:
    """The folders above ``path`` that do not exist yet, innermost first: what writing ``path``
    creates, for :func:`remove_empty_dirs` to take back when that write fails."""
    out = []
    for p in Path(path).parents:
        if p.exists() or p.is_symlink():
            break
        out.append(p)
    return out


def remove_empty_dirs(folders) -> None:
    """Remove each of ``folders`` (innermost first, as :func:`missing_parents` gives them) while it
    is an empty folder; stop at the first that is not (somebody else's files are never touched)."""
    for p in folders:
        try:
            if p.is_symlink():
                break
            p.rmdir()
        except OSError:
            break


def staging_dir(final: Path, *, kind: str = "output") -> Path:
    """A fresh, marked staging folder next to ``final`` (``.<name>.staging-XXXX``), for
    :func:`replace_dir`. Stale staging folders of dead drift-edge processes are removed first."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(final)
    stage = Path(tempfile.mkdtemp(prefix=f".{final.name}{_STAGING}", dir=final.parent))
    try:
        publish(stage)
        write_marker(stage, kind)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return stage


def try_lock(path: str | os.PathLike):
    """An exclusive ``flock`` on ``path`` (created, with its folder, where missing), not waiting:
    ``(the open lock file, None)`` when taken, this process's id written in it; ``(None, the id
    its holder wrote)`` when another process holds it. The lock lasts while the file stays open
    and ends with the process, however it ends (a killed run leaves nothing to clean up); the
    file stays (removing it would let two processes lock two different files). A symbolic link
    or anything but a regular file at ``path`` is refused (BadInput), never followed or written."""
    import fcntl
    import stat

    from .errors import BadInput
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = (os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise BadInput(f"the lock file {path} is a symbolic link; remove it (drift-edge makes its own)") from None
        raise
    f = os.fdopen(fd, "r+", encoding="utf-8")
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise BadInput(f"the lock file {path} is not a regular file; remove it (drift-edge makes its own)")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = f.read(64).strip() or None
            f.close()
            return None, holder
        f.truncate(0)
        f.write(f"{os.getpid()}\n")
        f.flush()
    except BaseException:
        f.close()
        raise
    return f, None


def refuse_inside_export(path: str | os.PathLike, flag: str) -> None:
    """BadInput where ``path`` (a file or folder to write, by its real path) lies inside an export
    folder, one holding a ``manifest.json``: only ``drift-edge export`` writes there."""
    from .errors import BadInput
    real = Path(os.path.realpath(path))
    for folder in (real.parent, *real.parent.parents):
        if (folder / "manifest.json").is_file():
            raise BadInput(f"{flag} {path} is inside the export folder {folder}; only `drift-edge export` writes "
                           "there: choose a path outside it")


def check_output_file(path: str | os.PathLike, *, flag: str = "--json", force: bool = False) -> Path:
    """Refuse (BadInput) a file path the tool must not or could not write, before any work: an
    existing folder at ``path``, an ancestor that is a file, a non-writable folder, a path inside
    an export folder (a folder holding a ``manifest.json``: only ``drift-edge export`` writes
    there), and, without ``force``, an existing ``.json`` or ``.toml`` file drift-edge did not write."""
    from .errors import BadInput

    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{flag} {path} is a folder; give a file path")
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise BadInput(f"{flag} {path}: {parent} is a file, not a folder; choose another path")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise BadInput(f"{flag} {path}: {parent} is not writable; choose another path")
            break
    refuse_inside_export(path, flag)
    from . import outputs
    if (path.exists() or path.is_symlink()) and not force and not outputs.ours(path):
        raise BadInput(f"{flag} {path} exists and was not written by drift-edge on this machine (or was changed "
                       "since); choose another path (or remove it)")
    outputs.claim(path)
    return path
