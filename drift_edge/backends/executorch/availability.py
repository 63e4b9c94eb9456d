"""Whether ExecuTorch can build and run a ``.pte`` here: ``(ok, detail)``, never an exception. A
host without it (the extra not installed, a wheel that cannot load) gets skip records, as a host
without OpenVINO or a C++ compiler does."""
from __future__ import annotations

from functools import lru_cache

#: the program's constant method that holds drift-edge's metadata JSON (export writes it, the session reads it)
METADATA_METHOD = "drift_edge_metadata"
INSTALL_HINT = "pip install 'drift-edge[executorch]' (with -c constraints-cpu.txt)"


def _why(e: Exception) -> str:
    msg = str(e).strip().splitlines()[0][:200] if str(e).strip() else ""
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def executorch_version() -> str | None:
    try:
        from importlib.metadata import version
        return version("executorch")
    except Exception:  # noqa: BLE001 - not installed, or broken metadata
        return None


@lru_cache(maxsize=1)
def runtime_available() -> tuple[bool, str]:
    """Whether a ``.pte`` can be *run*: the ExecuTorch runtime imports and has the XNNPACK delegate."""
    try:
        from executorch.extension.pybindings import portable_lib
        from executorch.runtime import Runtime
        Runtime.get()
        backends = list(portable_lib._get_registered_backend_names())
    except Exception as e:  # noqa: BLE001 - any failure of the runtime's import means "cannot run here"
        return False, f"the ExecuTorch runtime cannot be used here ({_why(e)}); {INSTALL_HINT}"
    if "XnnpackBackend" not in backends:
        return False, (f"this ExecuTorch runtime has no XNNPACK delegate (registered: {', '.join(backends) or 'none'}); "
                       f"{INSTALL_HINT}")
    return True, f"executorch {executorch_version()}, backends {', '.join(backends)}"


@lru_cache(maxsize=1)
def export_available() -> tuple[bool, str]:
    """Whether a ``.pte`` can be *built and checked* here: the exporter, the XNNPACK partitioner
    and the runtime (every file is validated through the session that deploys it)."""
    try:
        from executorch.backends.xnnpack.partition.xnnpack_partitioner import XnnpackPartitioner  # noqa: F401
        from executorch.exir import to_edge_transform_and_lower  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return False, f"the ExecuTorch exporter cannot be used here ({_why(e)}); {INSTALL_HINT}"
    return runtime_available()


@lru_cache(maxsize=1)
def quantizer_available() -> tuple[bool, str]:
    """Whether an int8 ``.pte`` can be built: the above, torchao's PT2E and ExecuTorch's XNNPACK quantizer."""
    ok, why = export_available()
    if not ok:
        return ok, why
    try:
        from executorch.backends.xnnpack.quantizer.xnnpack_quantizer import XNNPACKQuantizer  # noqa: F401
        from torchao.quantization.pt2e.quantize_pt2e import convert_pt2e, prepare_pt2e  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return False, f"PT2E with the XNNPACK quantizer cannot be used here ({_why(e)}); {INSTALL_HINT}"
    return True, why
