"""Can OpenVINO run here? ``openvino_available()`` answers without raising; ``skip_record`` is
what an artifact or measurement records when it cannot (status ``skipped`` with the reason)."""
from __future__ import annotations

from functools import lru_cache

from ...telemetry import disable_telemetry

RUNTIME = "openvino"
DEVICE = "CPU"
INSTALL_HINT = "pip install openvino nncf (see the README)"


@lru_cache(maxsize=1)
def _probe() -> tuple[bool, str]:
    disable_telemetry()
    try:
        import openvino as ov
    except ImportError as e:
        return False, f"openvino is not installed ({e.name or e}); {INSTALL_HINT}"
    except Exception as e:  # noqa: BLE001 - a broken install (missing shared library, ABI) reads the same
        return False, f"openvino cannot be imported: {type(e).__name__}: {_first_line(e)}"
    try:
        core = ov.Core()
        devices = list(core.available_devices)
    except Exception as e:  # noqa: BLE001
        return False, f"openvino {ov.__version__}: no runtime core ({type(e).__name__}: {_first_line(e)})"
    if DEVICE not in devices:
        return False, f"openvino {ov.__version__}: no CPU plugin (devices: {', '.join(devices) or 'none'})"
    try:  # an unsupported ISA shows up when the plugin first compiles
        from openvino import opset13 as ops
        x = ops.parameter([1, 4], ov.Type.f32, name="x")
        core.compile_model(ov.Model([ops.relu(x)], [x], "probe"), DEVICE, {"INFERENCE_NUM_THREADS": 1})
    except Exception as e:  # noqa: BLE001
        return False, f"openvino {ov.__version__}: the CPU plugin cannot compile on this host ({_first_line(e)})"
    return True, f"openvino {ov.__version__} with the CPU plugin"


def openvino_available(refresh: bool = False) -> tuple[bool, str]:
    """``(True, "openvino X with the CPU plugin")`` or ``(False, reason)``; never raises.

    Checks, in order: the package imports, a core starts, it lists the CPU plugin, and the plugin
    compiles a one-op model (where an unsupported ISA surfaces). Cached per process."""
    if refresh:
        _probe.cache_clear()
    return _probe()


def nncf_available() -> tuple[bool, str]:
    disable_telemetry()
    try:
        import nncf
    except ImportError as e:
        return False, f"nncf is not installed ({e.name or e}); {INSTALL_HINT}"
    except Exception as e:  # noqa: BLE001
        return False, f"nncf cannot be imported: {type(e).__name__}: {_first_line(e)}"
    return True, f"nncf {nncf.__version__}"


def versions() -> dict:
    """Installed openvino / nncf / openvino-telemetry versions (None where absent), without importing them."""
    from importlib.metadata import PackageNotFoundError, version
    out = {}
    for dist in ("openvino", "nncf", "openvino-telemetry"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    return out


def skip_record(path: str, precision: str, reason: str, **extra) -> dict:
    """The manifest/bench record of an OpenVINO artifact that could not be built or run here."""
    from ...records import skipped_artifact
    return skipped_artifact(path, RUNTIME, precision, reason, **extra)


def _first_line(e: BaseException) -> str:
    from ...errors import reason_line
    return reason_line(e) if str(e).strip() else ""
