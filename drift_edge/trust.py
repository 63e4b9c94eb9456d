"""Which artifacts are code, and how "made by this installation" is known.

TorchScript and ``.pt2`` artifacts are programs, not data: a TorchScript module can read and
write files when it runs, and a ``.pt2`` carries a shared library whose constructors run when it
is loaded. ``verified`` (drift_edge.artifacts) only says that the bytes are the ones the manifest
beside them names; a manifest can be written by anyone. So drift-edge loads a code-bearing artifact
only when it was **made by this installation**, or when the caller says it trusts the source
(``--trust-code``, ``allow_code=True``). ONNX and OpenVINO IR are graphs: they load without it.

How "made here" is known: the first export creates a random 256-bit key in
``$XDG_CONFIG_HOME/drift-edge/export.key`` (default ``~/.config``; ``DRIFT_EDGE_KEY_FILE``
overrides the path), readable by its owner only. Every TorchScript and ``.pt2`` record an export
writes carries ``signature``: an HMAC-SHA256 with that key over the artifact's sha256, runtime,
precision and path. At load, the record's signature must verify with this installation's key (and
the bytes must match the sha256, as for every artifact). A file copied from another machine, or a
manifest edited to point at another file, has no valid signature. Where the key cannot be written
(a read-only home), the export says so and its code-bearing artifacts need ``--trust-code``.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

from .errors import BadInput

SCHEME = "hmac-sha256/v1"
KEY_ENV = "DRIFT_EDGE_KEY_FILE"
TRUST_HINT = ("load it only if you trust where it came from: pass --trust-code (CLI) or allow_code=True "
              "(drift_edge.runtime.load), or re-export it on this machine")


def key_path() -> Path:
    if os.environ.get(KEY_ENV):
        return Path(os.environ[KEY_ENV])
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "drift-edge" / "export.key"


def _read_key(path: Path) -> bytes | None:
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    return raw if len(raw) == 32 else None


def load_key(create: bool = False) -> bytes | None:
    """This installation's key; created (0600, complete before it is visible, never replaced) when
    absent and ``create``. None where there is none and it cannot be made."""
    path = key_path()
    key = _read_key(path)
    if key is not None or not create:
        return key
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, secrets.token_bytes(32))
        finally:
            os.close(fd)
        try:
            os.link(tmp, path)        # create-if-absent: two processes making a key keep the first one
        except FileExistsError:
            pass
        finally:
            os.unlink(tmp)
    except OSError:
        return None
    return _read_key(path)


def _fields(rec) -> dict:
    """The signed fields of a record (an ArtifactRecord, or its manifest dict while it is built)."""
    if isinstance(rec, dict):
        return rec
    return {"sha256": rec.sha256, "runtime": rec.runtime, "precision": rec.precision, "path": rec.path,
            "signature": rec.extra("signature")}


def _message(rec) -> bytes:
    rec = _fields(rec)
    return "\n".join([SCHEME, str(rec.get("sha256")), str(rec.get("runtime")), str(rec.get("precision")),
                      str(rec.get("path"))]).encode("utf-8")


def sign(rec: dict) -> dict | None:
    """The ``signature`` of a code-bearing record made here, or None where no key can be made."""
    key = load_key(create=True)
    if key is None or not rec.get("sha256"):
        return None
    return {"scheme": SCHEME, "key_id": hashlib.sha256(key).hexdigest()[:16],
            "mac": hmac.new(key, _message(rec), hashlib.sha256).hexdigest()}


def made_here(rec: dict | None) -> bool:
    """Whether a record's signature verifies with this installation's key."""
    sig = None if rec is None else _fields(rec).get("signature")
    key = load_key()
    if not isinstance(sig, dict) or key is None or sig.get("scheme") != SCHEME or not isinstance(sig.get("mac"), str):
        return False
    return hmac.compare_digest(sig["mac"], hmac.new(key, _message(rec), hashlib.sha256).hexdigest())


def require_trusted(runtime: str, rec: dict | None, label: str, allow_code: bool) -> None:
    """BadInput unless ``runtime`` is not code, the caller allows code, or ``rec`` was made here."""
    from .catalog import runs_code
    if not runs_code(runtime) or allow_code or made_here(rec):
        return
    what = ("a TorchScript module (it can read and write files when it runs)" if runtime == "torchscript" else
            "a .pt2 package (its shared library runs code when it is loaded)")
    why = "it has no manifest record" if rec is None else "its record carries no valid signature of this installation"
    raise BadInput(f"{label} is {what}, and it was not made by this installation ({why}); {TRUST_HINT}")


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
