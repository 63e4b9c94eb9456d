"""``drift-edge models``: the four architectures of a preset, with params and GFLOPs."""
from __future__ import annotations

from ..complexity import model_record
from ..fileio import atomic_write_json, check_output_file
from ..mdtable import console
from ..models import PUBLISHED, get_preset, resolve_archs
from ._common import add_arch, add_json, add_preset

NAME = "models"
HELP = "list the architectures of a preset with params, GFLOPs (fvcore, batch 1) and input shape"


def add_arguments(p):
    add_preset(p, default="paper")
    add_arch(p)
    add_json(p)


def _published(arch: str) -> str:
    pm, gf = PUBLISHED["params_m"].get(arch), PUBLISHED["gflops"].get(arch)
    if pm is None:
        return "~2x single stream (no exact figure)"
    return f"{pm}M, {f'{gf[0]}-{gf[1]}' if isinstance(gf, tuple) else gf} GFLOPs"


def run(args) -> int:
    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    if args.json:
        check_output_file(args.json)
    records = [model_record(a, args.preset) for a in archs]
    print(f"preset {args.preset}: fvcore GFLOPs count one multiply-add as one flop, batch 1")
    cols = ["arch", "params", "params (M)", "GFLOPs", "input", "ratios"]
    rows = [[r["arch"], f"{r['params']:,}", f"{r['params'] / 1e6:.2f}", f"{r['gflops']:.3f}",
             "x".join(map(str, r["input_shape"])), r["n_ratios"]] for r in records]
    if args.preset == "paper":
        cols.append("published (i7-10700)")
        for row, r in zip(rows, records):
            row.append(_published(r["arch"]))
    print(console(cols, rows, align="lrrrlr" + "l" * (len(cols) - 6)))
    if args.json:
        atomic_write_json(args.json, {"schema_version": 1, "preset": args.preset, "records": records})
        print(f"wrote {args.json}")
    return 0
