"""Which artifacts are code, and how "made by this installation" is known.

TorchScript and ``.pt2`` artifacts are programs, not data: a TorchScript module can read and
write files when it runs, and a ``.pt2`` carries a shared library whose constructors run when it
is loaded. ``verified`` (drift_edge.artifacts) only says that the bytes are the ones the manifest
beside them names; a manifest can be written by anyone. So drift-edge loads a code-bearing artifact
only when it was **made by this installation for this export**, or when the caller says it trusts
the source (``--trust-code``, ``allow_code=True``). ONNX and OpenVINO IR are graphs: they load
without it.

How "made here" is known: the first export creates a random 256-bit key in
``$XDG_CONFIG_HOME/drift-edge/export.key`` (default ``~/.config``; ``DRIFT_EDGE_KEY_FILE``
overrides the path), readable by its owner only. Every TorchScript and ``.pt2`` record an export
writes carries ``signature``: an HMAC-SHA256 with that key over a canonical message (:func:`message`,
scheme :data:`SCHEME`) that binds the export the artifact was made for (preset, arch, weights
kind, the checkpoint's sha256) and the artifact record itself (runtime, precision, path, sha256,
bytes, companion files). At load, the record's signature must verify with this installation's key
over the identity of the manifest it is listed in: an artifact signed here for another
architecture, another checkpoint or random-init weights, copied over a file of this export with
a re-hashed manifest, is refused; so is a file copied from another machine, a manifest edited to
point at another file, and a signature of an earlier scheme (``hmac-sha256/v1`` bound only the
record: those exports are "not made here" now, and ``drift-edge run`` exports them again). Where
the key cannot be written (a read-only home), the export says so and its code-bearing artifacts
need ``--trust-code``.

The key is used only when it is what an export made (:func:`load_key`): a regular file (no symlink,
FIFO or device: it is opened with ``O_NOFOLLOW | O_NONBLOCK`` and checked with ``fstat``), owned
by the effective user, with no permission for group or others, of exactly 32 bytes (at most 33
are read). Anything else is refused in one line (BadInput, exit 2) that says how to fix it: a key
others can read would let them sign code this installation then runs, so it is not used, and not
silently replaced either. ``DRIFT_EDGE_KEY_FILE`` must be an absolute path (a relative one, or one
starting with ``~``, would be resolved against the folder drift-edge runs in: refused); a relative
``XDG_CONFIG_HOME`` is ignored, as the XDG Base Directory specification says, for ``~/.config``.
"""
from __future__ import annotations

import errno
import hashlib
import hmac
import json
import os
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path

from .errors import STORAGE_ERRNOS, BadInput, StorageError, storage_message

#: the signature scheme of code-bearing records; v1 (sha256, runtime, precision, path) no longer verifies
SCHEME = "hmac-sha256/v2"
KEY_ENV = "DRIFT_EDGE_KEY_FILE"
KEY_BYTES = 32
#: what a signature binds of the export an artifact was made for (:func:`export_identity`)
IDENTITY_KEYS = ("preset", "arch", "weights", "checkpoint_sha256")
#: a key that cannot be written for these is a full or failing disk (exit 2 naming the key), not a
#: home drift-edge may not write (EACCES, EROFS: the export goes on and says its code is unsigned)
_DISK_FULL = STORAGE_ERRNOS - {errno.EROFS}
TRUST_HINT = ("load it only if you trust where it came from: pass --trust-code (CLI) or allow_code=True "
              "(drift_edge.runtime.load), or re-export it on this machine")


# ---------------------------------------------------------------- the key
def key_path() -> Path:
    """Where this installation's key is: ``$DRIFT_EDGE_KEY_FILE`` (absolute, else BadInput), else
    ``$XDG_CONFIG_HOME/drift-edge/export.key`` (a relative or empty XDG_CONFIG_HOME is ignored:
    ``~/.config``)."""
    raw = os.environ.get(KEY_ENV)
    if raw:
        if not os.path.isabs(raw):
            raise BadInput(f"${KEY_ENV}={raw!r} is not an absolute path (drift-edge would read the signing key "
                           "from the folder it runs in, which others may write; a '~' is not expanded): set it to "
                           f"an absolute path, e.g. {KEY_ENV}=\"$HOME/.config/drift-edge/export.key\", or unset it")
        return Path(raw)
    base = os.environ.get("XDG_CONFIG_HOME") or ""
    if not os.path.isabs(base):          # XDG Base Directory: relative paths are invalid and ignored
        home = os.path.expanduser("~")
        if not os.path.isabs(home):
            raise BadInput(f"cannot find your home folder for the signing key; set ${KEY_ENV} to an absolute path")
        base = os.path.join(home, ".config")
    return Path(base) / "drift-edge" / "export.key"


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symlink")):
        if test(mode):
            return name
    return "not a regular file"


def _read_key(path: Path) -> bytes | None:
    """The key at ``path``; None where there is none; BadInput (how to fix it) where the file is
    not one drift-edge made: a symlink, not a regular file, another user's, readable or writable
    by group or others, or not 32 bytes."""
    remake = f"delete it (rm {path}) and the next export makes a new key"
    flags = (os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise BadInput(f"the signing key {path} is a symlink; drift-edge reads its key only from a regular file "
                           f"it owns: replace the link by the file itself (chmod 600), or {remake}") from None
        raise BadInput(f"cannot read the signing key {path} ({e.strerror}); make it yours and `chmod 600 {path}`, "
                       f"or {remake}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise BadInput(f"the signing key {path} is {_kind(st.st_mode)}, not a regular file; {remake}, or point "
                           f"${KEY_ENV} at a key file")
        euid = os.geteuid() if hasattr(os, "geteuid") else None
        if euid is not None and st.st_uid != euid:
            raise BadInput(f"the signing key {path} is owned by uid {st.st_uid}, not by you (uid {euid}): whoever "
                           f"owns it can sign code this installation runs; {remake} (as you)")
        if st.st_mode & 0o077:
            raise BadInput(f"the signing key {path} has mode {stat.S_IMODE(st.st_mode):04o}: group or others can read "
                           f"or replace it, and sign code this installation runs; run `chmod 600 {path}` (if others "
                           f"may have read it, {remake} and re-export)")
        if st.st_size != KEY_BYTES:
            raise BadInput(f"the signing key {path} holds {st.st_size} bytes, not {KEY_BYTES}: not a drift-edge key; "
                           f"{remake}")
        data = b""
        while len(data) <= KEY_BYTES:
            block = os.read(fd, KEY_BYTES + 1 - len(data))
            if not block:
                break
            data += block
    except BlockingIOError:
        raise BadInput(f"the signing key {path} cannot be read without waiting; {remake}") from None
    except OSError as e:
        raise BadInput(f"cannot read the signing key {path} ({e.strerror}); {remake}") from None
    finally:
        os.close(fd)
    if len(data) != KEY_BYTES:
        raise BadInput(f"the signing key {path} changed size while it was read ({len(data)} bytes); {remake}")
    return data


def load_key(create: bool = False) -> bytes | None:
    """This installation's key; created (0600, complete before it is visible, never replaced) when
    absent and ``create``. None where there is none and it cannot be made (a home drift-edge may not
    write); StorageError (exit 2, naming the key) where the disk is full or failing; BadInput where
    the file at :func:`key_path` is not a key drift-edge would use (:func:`_read_key`). Whatever
    fails, no temporary file is left and no short key is ever linked into place."""
    path = key_path()
    key = _read_key(path)
    if key is not None or not create:
        return key
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    made = False
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
        made = True
        try:
            data = memoryview(secrets.token_bytes(KEY_BYTES))
            while data:                   # a short write (a disk filling up) is written on, never linked short
                n = os.write(fd, data)
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                data = data[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.link(tmp, path)        # create-if-absent: two processes making a key keep the first one
        except FileExistsError:
            pass
    except OSError as e:
        if e.errno in _DISK_FULL:     # the disk, not the home's permissions: stop, naming the key
            raise StorageError(storage_message(OSError(e.errno, e.strerror), path)) from None
        return None                   # a read-only or foreign home: the export says its code is unsigned
    finally:
        if made:                      # complete or not, the temporary file never outlives this call
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return _read_key(path)


# ---------------------------------------------------------------- what a signature binds
def export_identity(export) -> dict:
    """What identifies the export an artifact belongs to, from an :class:`drift_edge.artifacts.Export`
    or a manifest (dict): preset, arch, weights kind and the checkpoint's sha256."""
    m = getattr(export, "manifest", export)
    m = m if isinstance(m, Mapping) else {}
    ck = m.get("checkpoint")
    return {"preset": m.get("preset"), "arch": m.get("arch"), "weights": m.get("weights"),
            "checkpoint_sha256": ck.get("sha256") if isinstance(ck, Mapping) else None}


def _artifact_fields(rec) -> dict:
    """The signed fields of a record (an ArtifactRecord, or its manifest dict while it is built)."""
    if isinstance(rec, Mapping):
        comps = rec.get("companions") or []
        comps = [[c.get("path"), c.get("sha256"), c.get("bytes")] for c in comps if isinstance(c, Mapping)] \
            if isinstance(comps, list) else [["(not a list)", None, None]]
        return {"runtime": rec.get("runtime"), "precision": rec.get("precision"), "path": rec.get("path"),
                "sha256": rec.get("sha256"), "bytes": rec.get("bytes"), "companions": comps}
    return {"runtime": rec.runtime, "precision": rec.precision, "path": rec.path, "sha256": rec.sha256,
            "bytes": rec.bytes, "companions": [[c.path, c.sha256, c.bytes] for c in rec.companions]}


def _signature_of(rec):
    if rec is None:
        return None
    return rec.get("signature") if isinstance(rec, Mapping) else rec.extra("signature")


def message(identity: Mapping, rec) -> bytes:
    """The signed message: canonical JSON (sorted keys, no spaces, ASCII) of
    ``{"scheme": SCHEME, "export": {preset, arch, weights, checkpoint_sha256},
    "artifact": {runtime, precision, path, sha256, bytes, companions: [[path, sha256, bytes], ...]}}``."""
    doc = {"scheme": SCHEME, "export": {k: identity.get(k) for k in IDENTITY_KEYS}, "artifact": _artifact_fields(rec)}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")


def _mac(key: bytes, identity: Mapping, rec) -> str | None:
    try:
        return hmac.new(key, message(identity, rec), hashlib.sha256).hexdigest()
    except (TypeError, ValueError):      # a record holding what JSON cannot carry: nothing drift-edge signed
        return None


def sign(rec, export) -> dict | None:
    """The ``signature`` of a code-bearing record made here for ``export`` (the manifest being
    built, or anything :func:`export_identity` reads), or None where no key can be made."""
    identity = export_identity(export)
    if not rec.get("sha256") or not all(isinstance(identity[k], str) and identity[k] for k in ("preset", "arch", "weights")):
        return None
    key = load_key(create=True)
    mac = None if key is None else _mac(key, identity, rec)
    if mac is None:
        return None
    return {"scheme": SCHEME, "key_id": hashlib.sha256(key).hexdigest()[:16], "export": identity, "mac": mac}


def _show(identity: Mapping) -> str:
    ck = identity.get("checkpoint_sha256")
    return (f"{identity.get('preset')}/{identity.get('arch')}, {identity.get('weights')} weights, checkpoint "
            + (f"{ck[:12]}..." if isinstance(ck, str) else "none"))


def why_not_made_here(rec, export=None) -> str | None:
    """None when ``rec``'s signature verifies with this installation's key for ``export`` (an
    Export or a manifest), else why not, in a phrase. Without ``export``, only against the export
    the signature itself names (a bare record): every loader passes the export that lists it."""
    if rec is None:
        return "it has no manifest record"
    sig = _signature_of(rec)
    if not isinstance(sig, Mapping):
        return "its record carries no signature"
    if sig.get("scheme") != SCHEME:
        return (f"its signature is of scheme {str(sig.get('scheme'))[:40]!r}, not {SCHEME} (which binds the export: "
                "re-export it)")
    claimed = sig.get("export")
    if not isinstance(sig.get("mac"), str) or not isinstance(claimed, Mapping):
        return "its record carries no valid signature of this installation"
    claimed = {k: claimed.get(k) for k in IDENTITY_KEYS}
    key = load_key()
    if key is None:
        return f"this installation has no signing key ({key_path()})"
    want = _mac(key, claimed, rec)
    if want is None or not hmac.compare_digest(sig["mac"], want):
        return "its record carries no valid signature of this installation"
    if export is not None:
        have = export_identity(export)
        if claimed != have:
            return f"it was signed here for another export ({_show(claimed)}), its manifest is {_show(have)}"
    return None


def made_here(rec, export=None) -> bool:
    """Whether a record's signature verifies with this installation's key, for ``export`` (the
    Export or manifest it is listed in; None: only the export the signature names)."""
    return why_not_made_here(rec, export) is None


def require_trusted(runtime: str, rec, label: str, allow_code: bool, export) -> None:
    """BadInput unless ``runtime`` is not code, the caller allows code, or ``rec`` was made here
    for ``export`` (the Export whose manifest lists it)."""
    from .catalog import runs_code
    if not runs_code(runtime) or allow_code:
        return
    why = why_not_made_here(rec, export)
    if why is None:
        return
    what = ("a TorchScript module (it can read and write files when it runs)" if runtime == "torchscript" else
            "a .pt2 package (its shared library runs code when it is loaded)")
    raise BadInput(f"{label} is {what}, and it was not made by this installation for this export ({why}); {TRUST_HINT}")


# ---------------------------------------------------------------- signed results
#: a CI that takes results from elsewhere shares this key (hex or text) with the machines that measure
RESULTS_KEY_ENV = "DRIFT_EDGE_RESULTS_KEY"
RESULTS_SCHEME = "hmac-sha256/results-v1"


def _results_key() -> bytes | None:
    raw = os.environ.get(RESULTS_KEY_ENV)
    return raw.encode("utf-8") if raw else None


def _canonical(doc: dict) -> bytes:
    import json
    return json.dumps({k: v for k, v in doc.items() if k != "signature"}, sort_keys=True,
                      separators=(",", ":"), allow_nan=False).encode("utf-8")


def sign_results(doc: dict) -> dict:
    """``doc`` with ``signature`` (HMAC-SHA256 of its canonical JSON) where ``DRIFT_EDGE_RESULTS_KEY``
    is set; unchanged otherwise."""
    key = _results_key()
    if key is None:
        return doc
    return {**doc, "signature": {"scheme": RESULTS_SCHEME,
                                 "mac": hmac.new(key, _canonical(doc), hashlib.sha256).hexdigest()}}


def require_signed_results(doc: dict, label: str) -> None:
    """BadInput unless ``doc`` carries a signature that verifies with ``DRIFT_EDGE_RESULTS_KEY``."""
    key = _results_key()
    if key is None:
        raise BadInput(f"--require-signed needs the shared key in ${RESULTS_KEY_ENV}")
    sig = doc.get("signature")
    if not isinstance(sig, dict) or sig.get("scheme") != RESULTS_SCHEME or not isinstance(sig.get("mac"), str):
        raise BadInput(f"{label} is not signed; measure with ${RESULTS_KEY_ENV} set, or drop --require-signed")
    try:
        want = hmac.new(key, _canonical(doc), hashlib.sha256).hexdigest()
    except ValueError:
        raise BadInput(f"{label} holds numbers JSON cannot carry; not signed results") from None
    if not hmac.compare_digest(sig["mac"], want):
        raise BadInput(f"{label}: its signature does not verify: the results were changed after they were "
                       "measured, or signed with another key")
