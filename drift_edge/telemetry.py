"""Keep OpenVINO, NNCF and ONNX Runtime from sending usage data: ``disable_telemetry()`` at every
process start.

``openvino`` depends on ``openvino-telemetry``; ``openvino.convert_model`` (the OVC code path) and
NNCF (``nncf.quantize`` and friends) report usage through it to Google Analytics. With no consent
file (``~/intel/openvino_telemetry``) both treat the user as *consenting* (``enable_opt_in_dialog=False``)
and write a client-id file under ``~/intel``. A benchmarking tool on a robot or in CI must send
nothing, so every drift-edge command calls this before anything imports openvino or nncf.

What is set, and where it is documented:

- ``OPENVINO_TELEMETRY_OPTOUT=1``: the openvino-telemetry README (PyPI, section "Consent"):
  "To disable telemetry regardless of the consent file ... no data is sent and nothing is written
  to the local machine". The library checks it when it initialises *and* before every send
  (``Telemetry.opted_out_by_env``), so it also holds when set after an import. It covers OVC
  (``openvino.convert_model``) and NNCF, which both go through openvino-telemetry.
- ``NNCF_CI=1``: ``nncf.definitions.NNCF_CI_ENV_VAR_NAME`` ("Must be set in CI environments");
  when set at import, ``nncf.telemetry.wrapper`` replaces NNCF's telemetry object by a stub, so
  NNCF sends nothing even with an openvino-telemetry too old to know the variable above. It must
  be set *before* ``import nncf`` (the decorators hold a reference to the object).
- ``ORT_DISABLE_TELEMETRY=1``: ONNX Runtime >= 1.29 ships POSIX (1DS) telemetry, on by default in
  the official Linux wheels (upstream PR "Add POSIX telemetry", #27379; the variable is named in
  the 1.29 release discussion and in ``libonnxruntime.so`` 1.32). Without it, the first session
  writes ``~/.cache/Microsoft/DeveloperTools/.onnxruntime/deviceid`` and queues uploads; with it
  nothing is written (checked with onnxruntime 1.32). The native library reads it when its
  environment is created, so it must be set before the first ``InferenceSession``.
- The other documented opt-out, ``opt_in_out --opt_out`` (OpenVINO docs "OpenVINO Telemetry", NNCF
  README "Telemetry"), writes ``0`` into ``~/intel/openvino_telemetry``: a file in the user's home,
  so it is not used here; ``consent_file_status()`` only reports it.

Nothing is written anywhere; the function is idempotent and cheap (it imports none of these
libraries, only reads the installed openvino-telemetry version).
"""
from __future__ import annotations

import os
import sys

#: environment variables set by ``disable_telemetry`` (value "1" each)
OPT_OUT_ENV = {"OPENVINO_TELEMETRY_OPTOUT": "1", "NNCF_CI": "1", "ORT_DISABLE_TELEMETRY": "1"}
#: modules that read the opt-out once (import / first session); imported earlier, the call may be too late
EARLY_MODULES = ("nncf", "openvino_telemetry", "onnxruntime")
#: first openvino-telemetry release checked to honour OPENVINO_TELEMETRY_OPTOUT (its README documents it)
ENV_OPTOUT_SINCE = (2026, 5, 0)


def _version_tuple(v: str) -> tuple[int, ...]:
    out = []
    for part in v.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        out.append(int(digits) if digits else 0)
    return tuple(out)


def _telemetry_version() -> str | None:
    """The installed openvino-telemetry version, or None, importing neither it nor (where it is
    installed from a wheel, or not at all) ``importlib.metadata``, which costs a bench worker of
    ONNX Runtime tens of milliseconds (email, csv, zipfile, ...): where the package is found, its
    ``openvino_telemetry-<version>.dist-info`` folder beside it names the version (the wheel
    format fixes that name); anything else (an egg, a source tree) asks importlib.metadata."""
    import importlib.util
    try:
        spec = importlib.util.find_spec("openvino_telemetry")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None
    for where in spec.submodule_search_locations or ():
        parent = os.path.dirname(os.path.abspath(where))
        try:
            names = os.listdir(parent)
        except OSError:
            continue
        found = [n for n in names if n.lower().startswith("openvino_telemetry-") and n.endswith(".dist-info")]
        if len(found) == 1:
            return found[0][len("openvino_telemetry-"):-len(".dist-info")]
    try:
        from importlib.metadata import PackageNotFoundError, version
    except ImportError:  # pragma: no cover - Python < 3.8
        return None
    try:
        return version("openvino-telemetry")
    except PackageNotFoundError:
        return None


def _neutralise_sender() -> bool:
    """Last resort for an openvino-telemetry that predates the env opt-out: make its sender a no-op."""
    try:
        from openvino_telemetry.utils import sender
    except Exception:  # noqa: BLE001 - not installed or its layout changed
        return False
    sender.TelemetrySender.send = lambda self, backend, message: None
    return True


def disable_telemetry() -> dict:
    """Opt out of OpenVINO/NNCF/ONNX Runtime telemetry for this process and its children (module docstring).

    Safe to call any number of times, before or after importing openvino/nncf (before is what
    makes it complete). Returns what was done: ``env`` (the variables set), ``late`` (opt-out
    modules already imported), ``openvino_telemetry`` (installed version or None) and
    ``sender_neutralised`` (True only for an old openvino-telemetry that ignores the env variable).
    """
    for key, value in OPT_OUT_ENV.items():
        os.environ[key] = value
    late = [m for m in EARLY_MODULES if m in sys.modules]
    ver = _telemetry_version()
    neutralised = False
    if ver is not None and _version_tuple(ver) < ENV_OPTOUT_SINCE:
        neutralised = _neutralise_sender()
    return {"env": dict(OPT_OUT_ENV), "late": late, "openvino_telemetry": ver,
            "sender_neutralised": neutralised}


def telemetry_disabled() -> bool:
    """True when this process carries the opt-out variables."""
    return all(os.environ.get(k, "").strip() == v for k, v in OPT_OUT_ENV.items())


def consent_file_status() -> dict:
    """Where openvino-telemetry would keep its consent file and what it says (read only)."""
    home = os.path.expanduser("~")
    path = os.path.join(home, "intel", "openvino_telemetry")
    if os.name == "nt":
        path = os.path.join(os.path.expandvars("$LOCALAPPDATA"), "Intel Corporation", "openvino_telemetry")
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            content = f.readline().strip()
    except OSError:
        return {"path": path, "exists": False, "content": None}
    return {"path": path, "exists": True, "content": content}
