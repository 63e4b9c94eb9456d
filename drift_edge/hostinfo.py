"""What machine a number was measured on: CPU model, cores, ISA flags, host class, library versions.
Standard library only (psutil if installed): importing it or calling :func:`host_info` imports no
runtime and no model code.

The **host class** names what a CPU's int8 and reduced-precision kernels can do, which decides how
much int8 buys over fp32 there (docs/budgets.md, "Host classes"); budgets, ``auto`` choices and claims are
stated per class. :func:`classify` is a pure function of ISA flags, so the logic is testable on
any host from recorded or constructed results.
"""
from __future__ import annotations

import os
import platform
import sys
from functools import lru_cache

ISA_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16",
             "asimd", "asimddp", "sve", "i8mm")
#: the host classes, best int8 first within each family; profiles name these in ``host_class``
HOST_CLASSES = ("amx", "avx512_vnni", "avx_vnni", "avx512", "avx2", "sve", "neon_dotprod", "neon")
#: what each class means, for messages and the README
HOST_CLASS_INFO = {
    "amx": "x86 with AMX-int8 tiles (Sapphire Rapids and later Xeons)",
    "avx512_vnni": "x86 with AVX-512 VNNI (Cascade Lake, Ice Lake, Zen 4), no AMX",
    "avx_vnni": "x86 with AVX-VNNI on 256-bit vectors (Alder Lake and later client cores), no AVX-512 VNNI",
    "avx512": "x86 with AVX-512 but no VNNI (Skylake-SP): int8 through vpmaddubsw, which saturates",
    "avx2": "x86 with AVX2 + FMA only (Haswell to Zen 3): int8 through vpmaddubsw, ~2x the fp32 MACs per cycle",
    "sve": "Arm with SVE (Neoverse V1/V2/N2: Graviton3/4, Grace; Cortex-X): dot-product and, with i8mm, SMMLA",
    "neon_dotprod": "Arm with the dot-product extension but no SVE (Cortex-A76/A78, Neoverse N1: Jetson Orin, Pi 5)",
    "neon": "Arm NEON without dot-product (Cortex-A53/A72)",
}
#: a host that fits no class (an x86 without AVX2, an ISA not read): no class budget applies to it
OTHER = "other"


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
    """The ISA flags recorded with an artifact, plus ``amx`` (any AMX int8/tile support) and the
    ``host_class`` they make."""
    f = isa_flags()
    return {**f, "amx": f["amx_int8"] or f["amx_tile"], "host_class": host_class()}


def classify(isa: dict | None, machine: str | None = None) -> str:
    """The host class of a set of ISA flags (``host.isa`` of a results file, ``host_isa`` of a
    manifest, or :func:`isa_flags`); :data:`OTHER` where none fits or the flags are unknown."""
    f = {k: bool(v) for k, v in (isa or {}).items() if isinstance(v, bool)}
    arm = str(machine or "").lower() in ("aarch64", "arm64") or f.get("asimd", False)
    if arm:
        if f.get("sve"):
            return "sve"
        return "neon_dotprod" if f.get("asimddp") else "neon"     # every AArch64 core has ASIMD (NEON)
    if f.get("amx_int8"):
        return "amx"
    if f.get("avx512_vnni"):
        return "avx512_vnni"
    if f.get("avx_vnni"):
        return "avx_vnni"
    if f.get("avx512f"):
        return "avx512"
    if f.get("avx2"):
        return "avx2"
    return OTHER


def host_class_of(host: dict | None) -> str:
    """The host class of a results document's ``host`` block: its recorded ``host_class``, else
    derived from its ``isa`` flags and ``machine`` (results of older versions)."""
    host = host or {}
    hc = host.get("host_class")
    if isinstance(hc, str) and (hc in HOST_CLASSES or hc == OTHER):
        return hc
    return classify(host.get("isa"), host.get("machine"))


def host_class() -> str:
    """This machine's host class."""
    return classify(isa_flags(), platform.machine())


def int8_saturates(cls: str | None = None) -> bool:
    """Whether U8S8 products can saturate on this host class (``cls``, default this machine):
    x86 without VNNI multiplies u8 x s8 pairs into int16 (vpmaddubsw), so 8-bit weights need
    ``reduce_range`` (7 bits) or uint8 weights there; VNNI, AMX and Arm accumulate exactly."""
    cls = host_class() if cls is None else cls
    if cls in ("avx2", "avx512"):
        return True
    return cls == OTHER and platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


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


#: the libraries whose versions a results file, a manifest and a checkpoint record
LIBRARIES = ("torch", "numpy", "onnx", "onnxruntime", "onnxscript", "fvcore", "safetensors", "openvino", "nncf",
             "torchao", "executorch")


def library_versions() -> dict:
    """Python's version and every installed library of :data:`LIBRARIES` (absent ones left out),
    read from the installed distributions' metadata: nothing is imported (torch alone costs a
    process seconds, and a deploy host may not have it)."""
    from importlib.metadata import PackageNotFoundError, version
    v = {"python": platform.python_version()}
    for dist in LIBRARIES:
        try:
            v[dist] = version(dist)
        except PackageNotFoundError:   # not installed, or not as a distribution (a source build on
            mod = sys.modules.get(dist)  # sys.path): an imported module still says its version
            if getattr(mod, "__version__", None):
                v[dist] = str(mod.__version__)
    return v


def host_info() -> dict:
    info = {"cpu_model": cpu_model(), **core_counts(), "machine": platform.machine(),
            "os": f"{platform.system()} {platform.release()}", "hostname": platform.node(),
            "isa": isa_flags(), "host_class": host_class(), "versions": library_versions()}
    try:
        info["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    return info
