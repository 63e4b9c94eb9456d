"""What machine a number was measured on: CPU model, cores, ISA flags, library versions."""
from __future__ import annotations

import os
import platform
from functools import lru_cache

ISA_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16")


@lru_cache(maxsize=1)
def _cpuinfo() -> tuple[str, frozenset]:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, val = line.partition(":")
                key = key.strip()
                if key == "model name" and model in ("", platform.machine(), platform.processor()):
                    model = val.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(val.split())
    except OSError:
        pass
    return model, frozenset(flags)


def isa_flags() -> dict[str, bool]:
    flags = _cpuinfo()[1]
    return {f: f in flags for f in ISA_FLAGS}


def isa_record() -> dict[str, bool]:
    """The ISA flags recorded with an artifact, plus ``amx``: any AMX int8/tile support."""
    f = isa_flags()
    return {**f, "amx": f["amx_int8"] or f["amx_tile"]}


def has_vnni() -> bool:
    """VNNI (AVX512-VNNI or AVX-VNNI) makes 8-bit dot products exact without reduce_range."""
    f = isa_flags()
    return f["avx512_vnni"] or f["avx_vnni"] or f["amx_int8"]


def cpu_model() -> str:
    return _cpuinfo()[0]


def core_counts() -> dict[str, int]:
    logical = os.cpu_count() or 1
    try:
        import psutil
        physical = psutil.cpu_count(logical=False) or logical
    except Exception:  # noqa: BLE001
        physical = logical
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = logical
    return {"cores_logical": logical, "cores_physical": physical, "cores_usable": usable}


def host_info() -> dict:
    from .checkpoint import library_versions
    info = {"cpu_model": cpu_model(), **core_counts(), "machine": platform.machine(),
            "os": f"{platform.system()} {platform.release()}", "hostname": platform.node(),
            "isa": isa_flags(), "versions": library_versions()}
    try:
        info["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    return info
