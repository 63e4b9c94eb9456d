"""What machine a number was measured on: CPU model, cores, ISA flags, host class, library versions.
Standard library only (psutil if installed): importing it or calling :func:`host_info` imports no
runtime and no model code.

The **host class** names what a CPU's int8 and reduced-precision kernels can do, which decides how
much int8 buys over fp32 there (docs/budgets.md, "Host classes"); budgets, ``auto`` choices and claims are
stated per class. :func:`classify` is a pure function of ISA flags, so the logic is testable on
any host from recorded or constructed results.

On Arm the flags are read from ``getauxval(AT_HWCAP/AT_HWCAP2)`` (:func:`read_hwcaps`, replaceable
in tests) before /proc/cpuinfo, and the model from ``CPU part``; :func:`emulation` says whether this
process runs under a user-mode emulator (qemu-user), whose times are never a latency (#37).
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


#: the ``platform.machine()`` names of each CPU family
_ARM_MACHINES = ("aarch64", "arm64", "armv8l", "armv8b")
_X86_MACHINES = ("x86_64", "amd64", "i386", "i486", "i586", "i686", "x86")

#: ``getauxval`` keys (``<elf.h>``) and the Linux arm64 bits that decide a host class
#: (arch/arm64/include/uapi/asm/hwcap.h): ISA flag -> bit of AT_HWCAP, and of AT_HWCAP2
AT_HWCAP, AT_HWCAP2 = 16, 26
ARM_HWCAP = {"asimd": 1 << 1, "asimddp": 1 << 20, "sve": 1 << 22}
ARM_HWCAP2 = {"sve2": 1 << 1, "i8mm": 1 << 13}

#: ``CPU part`` of /proc/cpuinfo for implementer 0x41 (Arm Ltd), as util-linux's lscpu names them
ARM_PARTS = {
    0xd03: "Cortex-A53", 0xd04: "Cortex-A35", 0xd05: "Cortex-A55", 0xd07: "Cortex-A57", 0xd08: "Cortex-A72",
    0xd09: "Cortex-A73", 0xd0a: "Cortex-A75", 0xd0b: "Cortex-A76", 0xd0c: "Neoverse N1", 0xd0d: "Cortex-A77",
    0xd0e: "Cortex-A76AE", 0xd40: "Neoverse V1", 0xd41: "Cortex-A78", 0xd42: "Cortex-A78AE", 0xd44: "Cortex-X1",
    0xd46: "Cortex-A510", 0xd47: "Cortex-A710", 0xd48: "Cortex-X2", 0xd49: "Neoverse N2", 0xd4a: "Neoverse E1",
    0xd4b: "Cortex-A78C", 0xd4c: "Cortex-X1C", 0xd4d: "Cortex-A715", 0xd4e: "Cortex-X3", 0xd4f: "Neoverse V2",
    0xd80: "Cortex-A520", 0xd81: "Cortex-A720", 0xd82: "Cortex-X4", 0xd84: "Neoverse V3", 0xd85: "Cortex-X925",
    0xd87: "Cortex-A725", 0xd8e: "Neoverse N3",
}
#: ``CPU implementer`` codes of other Arm licensees (named, part left as a number)
ARM_IMPLEMENTERS = {0x41: "ARM", 0x42: "Broadcom", 0x43: "Cavium", 0x46: "Fujitsu", 0x48: "HiSilicon",
                    0x4e: "NVIDIA", 0x50: "APM", 0x51: "Qualcomm", 0x61: "Apple", 0x6d: "Microsoft",
                    0xc0: "Ampere"}
UNKNOWN_ARM = "unknown Arm CPU"


def _family(machine: str | None) -> str | None:
    m = str(machine or "").lower()
    if m in _ARM_MACHINES or m.startswith("armv"):
        return "arm"
    if m in _X86_MACHINES:
        return "x86"
    return None


def read_hwcaps() -> tuple[int, int] | None:
    """``(getauxval(AT_HWCAP), getauxval(AT_HWCAP2))`` of this process, what the kernel (or qemu-user,
    which emulates the auxiliary vector exactly) says the CPU can do; None where libc has no
    ``getauxval`` and /proc/self/auxv cannot be read. Tests replace this function to feed the
    values of a board (tests/test_arm_host.py)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None)
        fn = libc.getauxval
        fn.restype, fn.argtypes = ctypes.c_ulong, (ctypes.c_ulong,)
        return int(fn(AT_HWCAP)), int(fn(AT_HWCAP2))
    except (OSError, AttributeError, ValueError):
        pass
    import struct
    try:                               # the same vector as the kernel wrote it: (key, value) words
        with open("/proc/self/auxv", "rb") as f:
            raw = f.read(1 << 16)
        pair = struct.calcsize("LL")
        vals = dict(struct.iter_unpack("LL", raw[: len(raw) // pair * pair]))
        return int(vals.get(AT_HWCAP, 0)), int(vals.get(AT_HWCAP2, 0))
    except (OSError, struct.error):
        return None


def hwcap_flags(hwcap: int, hwcap2: int = 0) -> set[str]:
    """The ISA flag names (:data:`ISA_FLAGS`, plus ``sve2``) that arm64 AT_HWCAP / AT_HWCAP2 words set."""
    return ({f for f, bit in ARM_HWCAP.items() if hwcap & bit}
            | {f for f, bit in ARM_HWCAP2.items() if hwcap2 & bit})


def _cpuinfo_family(text: str) -> str | None:
    """Which CPU family a /proc/cpuinfo text describes: ``x86`` (``vendor_id`` / ``flags`` lines),
    ``arm`` (``CPU implementer`` / ``Features``), None where neither shows."""
    keys = {line.partition(":")[0].strip() for line in text.splitlines()}
    if keys & {"vendor_id", "flags", "cpu family"}:
        return "x86"
    if keys & {"CPU implementer", "CPU part", "Features", "CPU architecture"}:
        return "arm"
    return None


def arm_model(text: str) -> str:
    """The CPU model an Arm /proc/cpuinfo names by its ``CPU implementer`` / ``CPU part`` lines:
    ``ARM Cortex-A76``, ``ARM Cortex-A76 + ARM Cortex-A55`` (big.LITTLE, in the order listed),
    ``NVIDIA part 0x004``; :data:`UNKNOWN_ARM` where it names none (or is another family's file)."""
    if _cpuinfo_family(text) != "arm":
        return UNKNOWN_ARM
    names, impl = [], None
    for line in text.splitlines():
        key, _, val = line.partition(":")
        key, val = key.strip(), val.strip()
        try:
            if key == "CPU implementer":
                impl = int(val, 16)
            elif key == "CPU part":
                part = int(val, 16)
                name = (f"ARM {ARM_PARTS[part]}" if impl == 0x41 and part in ARM_PARTS else
                        f"{ARM_IMPLEMENTERS.get(impl, f'implementer {impl:#x}' if impl is not None else 'Arm')} "
                        f"part {part:#05x}")
                if name not in names:
                    names.append(name)
        except ValueError:
            continue
    return " + ".join(names) or UNKNOWN_ARM


def _read_cpuinfo() -> str:
    """This machine's /proc/cpuinfo text (the seam tests feed a board's file through)."""
    return _read_text("/proc/cpuinfo", 1 << 20)


@lru_cache(maxsize=1)
def _cpuinfo() -> tuple[str, frozenset]:
    """``(CPU model, ISA flags)`` of this machine. On Arm the flags come from ``getauxval``
    (:func:`read_hwcaps`), as the field's libraries read them, before /proc/cpuinfo: qemu-user
    emulates the auxiliary vector but shows the guest the host's x86 /proc/cpuinfo, whose flags and
    model are never taken on an Arm machine. The Arm model is named by ``CPU part``
    (:func:`arm_model`), else :data:`UNKNOWN_ARM`."""
    text = _read_cpuinfo()
    if _family(platform.machine()) == "arm":
        caps = read_hwcaps()
        flags = hwcap_flags(*caps) if caps and caps[0] else set()
        if not flags and _cpuinfo_family(text) == "arm":
            flags = next((set(line.partition(":")[2].split()) for line in text.splitlines()
                          if line.partition(":")[0].strip() == "Features"), set())
        return arm_model(text), frozenset(flags)
    model, flags = platform.processor() or platform.machine(), set()
    for line in text.splitlines():
        key, _, val = line.partition(":")
        key = key.strip()
        if key == "model name" and model in ("", platform.machine(), platform.processor()):
            model = val.strip()
        elif key in ("flags", "Features") and not flags:
            flags = set(val.split())
    return model, frozenset(flags)


#: the environment variable that says a run is emulated (``1``) or is not (``0``), over the detection
EMULATED_ENV = "DRIFT_EDGE_EMULATED"
#: names the emulator where :data:`EMULATED_ENV` is set (default ``qemu-user``)
EMULATOR_ENV = "DRIFT_EDGE_EMULATOR"


def _read_text(path: str, limit: int = 4096) -> str:
    """At most ``limit`` characters of a kernel text file, "" where it cannot be read."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read(limit)
    except OSError:
        return ""


def emulation(machine: str | None = None, cpuinfo: str | None = None, modalias: str | None = None,
              release: str | None = None, env=None) -> dict:
    """Whether this process runs under a user-mode emulator (qemu-user: an aarch64 Python on an x86
    kernel), where a latency measures the emulator, not the CPU. ``{"emulated": bool, "emulator":
    str | None, "evidence": [str]}``. The evidence is what the kernel shows that the emulator does
    not translate: a /proc/cpuinfo of another CPU family than ``platform.machine()`` (qemu 7.2 on
    aarch64), ``/sys/devices/system/cpu/modalias`` of another family (seen through a bound fake
    cpuinfo too), a kernel release named for another family (``6.1.0-28-cloud-amd64``).
    ``DRIFT_EDGE_EMULATED=1`` says so explicitly (``0`` overrides the detection); ``DRIFT_EDGE_EMULATOR``
    names the emulator. The arguments stand in for the machine's files (tests)."""
    env = os.environ if env is None else env
    emulator = env.get(EMULATOR_ENV) or "qemu-user"
    forced = str(env.get(EMULATED_ENV, "")).strip().lower()
    if forced in ("0", "false", "no", "off"):
        return {"emulated": False, "emulator": None, "evidence": [f"{EMULATED_ENV}={env.get(EMULATED_ENV)}"]}
    machine = platform.machine() if machine is None else machine
    fam = _family(machine)
    evidence = [f"{EMULATED_ENV}={env.get(EMULATED_ENV)}"] if forced in ("1", "true", "yes", "on") else []
    if fam is not None:
        cpuinfo = _read_text("/proc/cpuinfo", 1 << 16) if cpuinfo is None else cpuinfo
        other = _cpuinfo_family(cpuinfo)
        if other not in (None, fam):
            evidence.append(f"a {machine} process reads the /proc/cpuinfo of an {other} CPU")
        modalias = _read_text("/sys/devices/system/cpu/modalias", 256) if modalias is None else modalias
        kind = modalias.strip().removeprefix("cpu:type:").split(":")[0].split(",")[0].lower()
        kfam = _family(kind)
        if kfam not in (None, fam):
            evidence.append(f"the kernel's /sys/devices/system/cpu/modalias is {kind}'s")
        release = platform.release() if release is None else release
        rel = release.lower()
        rfam = next((f for f, tags in (("x86", ("amd64", "x86_64", ".x86")), ("arm", ("arm64", "aarch64")))
                     if any(rel.endswith(t) for t in tags)), None)
        if rfam not in (None, fam):
            evidence.append(f"the kernel release {release} is named for {rfam}")
    return {"emulated": bool(evidence), "emulator": emulator if evidence else None, "evidence": evidence}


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


#: the most threads drift-edge runs a variant at, or reads a measurement of, on any host (a 1-16
#: sweep fits on every host; 4x oversubscription of a 64-core one does too): one ceiling for the
#: CLI, profiles, results files and the deploy loader
MAX_THREADS = 256


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity, where the OS has one (Linux), else
    every logical core."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def core_counts() -> dict[str, int]:
    logical = os.cpu_count() or 1
    try:
        import psutil
        physical = psutil.cpu_count(logical=False) or logical
    except Exception:  # noqa: BLE001
        physical = logical
    return {"cores_logical": logical, "cores_physical": physical, "cores_usable": usable_cores()}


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
    emu = emulation()
    info["emulated"] = emu["emulated"]         # a latency measured here is the emulator's (catalog.emulation_note)
    if emu["emulated"]:
        info["emulator"], info["emulation_evidence"] = emu["emulator"], emu["evidence"]
    try:
        info["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    return info
