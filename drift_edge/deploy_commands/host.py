"""``drift-edge-deploy host``: this machine as drift-edge names it (CPU model, host class, ISA
flags, cores, emulation, library versions), so a robot's budgets and results can be matched to the
right class (docs/budgets.md, "Host classes")."""
from __future__ import annotations

from ._args import add_json

NAME = "host"
HELP = "name this host: CPU model, host class, ISA flags, cores, emulation, library versions"
DESCRIPTION = ("Print this host the way drift-edge records it in results and manifests: CPU model, host class "
               "(what its int8 kernels can do), the ISA flags set, core counts, machine, whether this process runs "
               "under an emulator (whose times are not latencies) and the installed library versions.")


def add_arguments(p):
    add_json(p)


def describe(info: dict) -> list[tuple[str, str]]:
    """``(label, text)`` lines of a :func:`drift_edge.hostinfo.host_info` block."""
    from ..catalog import emulation_note
    from ..hostinfo import HOST_CLASS_INFO

    cls = info["host_class"]
    flags = [f for f, on in info["isa"].items() if on]
    lines = [("cpu", f"{info['cpu_model']} ({info['machine']})"),
             ("host class", f"{cls}: {HOST_CLASS_INFO.get(cls, 'fits no host class; no class budget applies')}"),
             ("isa flags", ", ".join(flags) or "none of those drift-edge reads"),
             ("cores", f"{info['cores_logical']} logical, {info['cores_physical']} physical, "
                       f"{info['cores_usable']} usable by this process")]
    if emulation_note(info):          # the label every latency measured here carries
        evidence = "; ".join(info.get("emulation_evidence") or []) or "no evidence recorded"
        lines.append(("emulated", f"yes ({info.get('emulator') or 'emulator'}): a time measured here is the "
                                  f"emulator's, not a latency of this CPU; evidence: {evidence}"))
    else:
        lines.append(("emulated", "no"))
    lines.append(("versions", ", ".join(f"{k} {v}" for k, v in info["versions"].items())))
    return lines


def run(args) -> int:
    from ..fileio import atomic_write_json, check_output_file
    from ..hostinfo import host_info
    from ..mdtable import printable

    if args.json:
        check_output_file(args.json)
    info = host_info()
    lines = describe(info)
    width = max(len(label) for label, _ in lines)
    for label, text in lines:
        print(f"{label:<{width}}  {printable(text)}")
    if args.json:
        atomic_write_json(args.json, {"schema_version": 1, **info})
        print(f"wrote {args.json}")
    return 0
