"""Which plain files drift-edge wrote: the output ledger.

A command replaces an existing file at an output path (``--json``, ``--reports``'s
``latest-*.json``, ``--calibrate --out``, a study's ``.json`` / ``.md``) only when drift-edge wrote
that very file on this machine and nobody changed it since. That is known, not guessed from the
content: every output file a command writes is entered here, real path -> sha256, in
``outputs.json`` beside this installation's key (drift_edge.trust.key_path: ``$XDG_CONFIG_HOME/
drift-edge/`` or the folder of ``$DRIFT_EDGE_KEY_FILE``), under a lock; a file is "ours" when its
real path is in the ledger with its current sha256. A hand-written profile, another tool's JSON
with a ``schema_version``, a ``notes.txt``, a results file the user edited: none is in the ledger,
so none is replaced (the command refuses before any work, exit 2).

Paths enter the ledger only when :func:`drift_edge.fileio.check_output_file` approved them in
this process and a fileio writer then wrote them (:func:`claim`, :func:`written`); the ledger keeps
the newest :data:`MAX_ENTRIES` entries. Where the ledger cannot be written (a read-only home), the
write still succeeds and the next run refuses to replace that file, saying how to proceed.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

LEDGER_NAME = "outputs.json"
MAX_ENTRIES = 4096
MAX_LEDGER_BYTES = 4 << 20
_CLAIMED: set[str] = set()


def ledger_path() -> Path:
    from .trust import key_path
    return key_path().parent / LEDGER_NAME


def _real(path) -> str:
    return os.path.realpath(os.fspath(path))


def _read(path: Path) -> dict[str, str]:
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > MAX_LEDGER_BYTES:
            return {}
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    entries = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(entries, dict):
        return {}
    return {k: v for k, v in entries.items() if isinstance(k, str) and isinstance(v, str)}


def claim(path) -> None:
    """``path`` is an output this process was allowed to write (check_output_file said so)."""
    _CLAIMED.add(_real(path))


def claimed(path) -> bool:
    return _real(path) in _CLAIMED


def written(path, sha256: str) -> bool:
    """Enter a claimed output just written with ``sha256``; False where the ledger cannot be
    written (never raises: the output itself is already in place)."""
    real = _real(path)
    if real not in _CLAIMED:
        return False
    ledger = ledger_path()
    try:
        import fcntl
        ledger.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        with open(ledger.with_name(LEDGER_NAME + ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            entries = _read(ledger)
            entries.pop(real, None)
            entries[real] = sha256                   # newest last: the oldest fall off first
            if len(entries) > MAX_ENTRIES:
                entries = dict(list(entries.items())[-MAX_ENTRIES:])
            tmp = ledger.with_name(f".{LEDGER_NAME}.{os.getpid()}.tmp")
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump({"tool": "drift-edge", "files": entries}, f)
            os.replace(tmp, ledger)
    except OSError:
        return False
    return True


def ours(path) -> bool:
    """Whether the file at ``path`` is one drift-edge wrote here and nobody changed since."""
    p = Path(path)
    if p.is_symlink() or not p.is_file():
        return False
    want = _read(ledger_path()).get(_real(p))
    if want is None:
        return False
    try:
        digest = hashlib.sha256()
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    except OSError:
        return False
    return digest.hexdigest() == want
