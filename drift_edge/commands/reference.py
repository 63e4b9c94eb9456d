"""``drift-edge reference``: the x86 reference bundle that ``drift-edge-deploy crosscheck`` checks
another CPU's kernels against (docs/arm.md)."""
from __future__ import annotations

import sys

from ._common import add_arch, add_force, add_preset, float_range, positive_int

NAME = "reference"
HELP = "write the x86 reference bundle (held-out samples, fp32 PyTorch and ONNX Runtime logits) for an Arm crosscheck"
DESCRIPTION = (
    "For every trained export of the preset and each of its ONNX Runtime artifacts, write to --out (atomically) "
    "reference.json and reference.npz: the export's held-out samples, the fp32 eager PyTorch logits, this host's "
    "ONNX Runtime logits (fp32 on the parity samples, int8 on all) and the int8 accuracy retention measured here. "
    "Copy the folder with the exports to the board and run `drift-edge-deploy crosscheck` there (docs/arm.md).")


def add_arguments(p):
    p.add_argument("--exports", metavar="DIR", default="exports",
                   help="export root holding <preset>/<arch>/manifest.json (default: exports)")
    add_preset(p)
    add_arch(p)
    p.add_argument("--samples", metavar="N", type=positive_int, default=None,
                   help="the first N held-out samples (default: all of them, 2016 for tiny)")
    p.add_argument("--parity-samples", metavar="P", type=positive_int, default=32,
                   help="samples the fp32 artifacts are compared on (default: 32; the emulated lane runs fp32 at "
                        "~0.5 s a sample)")
    tol = p.add_mutually_exclusive_group()
    tol.add_argument("--profile", metavar="NAME|PATH", default=None,
                     help="the profile whose accuracy budget naming onnxruntime:int8-static gives the tolerance "
                          "(default: ci-tiny)")
    tol.add_argument("--tolerance-pts", metavar="X", type=float_range(0.0, 100.0), default=None,
                     help="the largest acceptable int8 accuracy drop, in points (instead of a profile's)")
    p.add_argument("--out", metavar="FOLDER", required=True,
                   help="the bundle folder, replaced as a whole; an existing folder drift-edge did not write is "
                        "refused unless --force")
    add_force(p)


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def run(args) -> int:
    from ..crossref import make_reference
    from ..models import resolve_archs
    archs = None if args.arch == "all" else resolve_archs(args.arch)
    s = make_reference(args.exports, args.out, preset=args.preset, archs=archs, samples=args.samples,
                       parity_samples=args.parity_samples, tolerance_pts=args.tolerance_pts, profile=args.profile,
                       force=args.force, log=_log)
    print(f"wrote reference bundle {s['out']}/ ({', '.join(s['exports'])}: {s['artifacts']} ONNX Runtime artifacts, "
          f"reference.npz {s['bytes'] / 1e6:.1f} MB, tolerance {s['tolerance_pts']:g} pts from "
          f"{s['tolerance_source']}) in {s['seconds']:.1f} s")
    print(f"on the board: drift-edge-deploy crosscheck --exports exports --reference {s['out']} --json crosscheck.json")
    return 0
