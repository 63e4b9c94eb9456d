"""``drift-edge models``: the four architectures of a preset, with params and GFLOPs."""
from __future__ import annotations

from ..complexity import model_record
from ..fileio import atomic_write_json, check_output_file
from ..models import PUBLISHED, get_preset, resolve_archs
from ._common import add_arch, add_json, add_preset

NAME = "models"
HELP = "list the architectures of a preset with params, GFLOPs (fvcore, batch 1) and input shape"


def add_arguments(p):
    add_preset(p, default="paper")
    add_arch(p)
    add_json(p)


def run(args) -> int:
    get_preset(args.preset)
    archs = resolve_archs(args.arch)
    if args.json:
        check_output_file(args.json)
    records = [model_record(a, args.preset) for a in archs]
    print(f"preset {args.preset}: fvcore GFLOPs count one multiply-add as one flop, batch 1")
    hdr = f"{'arch':<14} {'params':>12} {'params (M)':>10} {'GFLOPs':>8}  {'input':<16} {'ratios':>6}"
    if args.preset == "paper":
        hdr += "  published (i7-10700)"
    print(hdr)
    print("-" * len(hdr))
    for r in records:
        line = (f"{r['arch']:<14} {r['params']:>12,} {r['params'] / 1e6:>10.2f} {r['gflops']:>8.3f}  "
                f"{'x'.join(map(str, r['input_shape'])):<16} {r['n_ratios']:>6}")
        if args.preset == "paper":
            pm = PUBLISHED["params_m"].get(r["arch"])
            gf = PUBLISHED["gflops"].get(r["arch"])
            if pm is not None:
                gf_s = f"{gf[0]}-{gf[1]}" if isinstance(gf, tuple) else f"{gf}"
                line += f"  {pm}M, {gf_s} GFLOPs"
            else:
                line += "  ~2x single stream (no exact figure)"
        print(line)
    if args.json:
        atomic_write_json(args.json, {"schema_version": 1, "preset": args.preset, "records": records})
        print(f"wrote {args.json}")
    return 0
