"""Can OpenVINO run here? ``openvino_available()`` answers without raising; ``skip_record`` is
what an artifact or measurement records when it cannot (status ``skipped`` with the reason)."""
from __future__ import annotations

import re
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
        return False, f"openvino cannot be imported: {type(e).__name__}: {reason_of(e)}"
    try:
        core = ov.Core()
        devices = list(core.available_devices)
    except Exception as e:  # noqa: BLE001
        return False, f"openvino {ov.__version__}: no runtime core ({type(e).__name__}: {reason_of(e)})"
    if DEVICE not in devices:
        return False, f"openvino {ov.__version__}: no CPU plugin (devices: {', '.join(devices) or 'none'})"
    try:  # an unsupported ISA shows up when the plugin first compiles
        from openvino import opset13 as ops
        x = ops.parameter([1, 4], ov.Type.f32, name="x")
        core.compile_model(ov.Model([ops.relu(x)], [x], "probe"), DEVICE, {"INFERENCE_NUM_THREADS": 1})
    except Exception as e:  # noqa: BLE001
        return False, f"openvino {ov.__version__}: the CPU plugin cannot compile on this host ({reason_of(e)})"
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
        return False, f"nncf cannot be imported: {type(e).__name__}: {reason_of(e)}"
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


#: lines OpenVINO stacks between its source locations and the reason: the frontend's "Converting
#: input model", "FrontEnd API failed with <kind>:" and any other heading that ends in a colon
_CONTEXT = re.compile(r"^\s*(Converting input model|.*:)\s*$")


def reason_of(e: BaseException, limit: int = 300) -> str:
    """The line of an OpenVINO error that says what is wrong ("node <layer> is missing mandatory
    attribute: name"), not where (``core.cpp:105``, :func:`drift_edge.errors.reason_line`) nor under
    which heading ("Converting input model"); a conversion's summary ("No conversion rule found for
    operations: X") where it gives one. Empty for an empty message."""
    from ...errors import reason_line
    text = str(e).strip()
    if not text:
        return ""
    lines = text.splitlines()
    if "Summary:" in (line.strip() for line in lines):
        after = lines[[line.strip() for line in lines].index("Summary:") + 1:]
        summary = [line.strip().lstrip("- ").strip() for line in after if line.strip().startswith("--")]
        if summary:
            return "; ".join(summary)[:limit]
    kept = [line for line in lines if not _CONTEXT.match(line)]
    return reason_line(RuntimeError("\n".join(kept)) if kept else e, limit)
