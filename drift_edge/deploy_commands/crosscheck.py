"""``drift-edge-deploy crosscheck``: the x86-exported ONNX artifacts on this CPU's kernels, against
the reference bundle ``drift-edge reference`` wrote on x86 (docs/arm.md). Exit 0 every check
holds, 1 one failed (named; the JSON is written first), 2 bad input.

Part of the slim ``drift-edge-runtime`` distribution: numpy, onnxruntime and drift_edge's deploy
modules only."""
from __future__ import annotations

import argparse
import math
import sys

from ._args import positive_int

NAME = "crosscheck"
HELP = "check x86-exported ONNX artifacts on this CPU's kernels: fp32 parity, int8 agreement and retention"
DESCRIPTION = (
    "Load every ONNX artifact the reference bundle names (sha256-verified; it must be the very file the bundle "
    "was made from) and run it here: fp32 logits against x86's on the parity samples (max abs diff within "
    "--fp32-atol), int8 top-1 against x86's int8 (at least 0.99), and the int8 accuracy retention on this host's "
    "kernels against the fp32 PyTorch reference, judged by the same rule and tolerance as on x86. Writes --json "
    "(also when a check fails) and prints a table.")


def _positive_float(text) -> float:
    try:
        v = float(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def add_arguments(p):
    from ..crosscheck import FP32_ATOL
    p.add_argument("--exports", metavar="DIR", default="exports",
                   help="export root the bundle's manifests are under (default: exports)")
    p.add_argument("--reference", metavar="FOLDER", required=True,
                   help="the bundle folder `drift-edge reference --out` wrote on x86 (reference.json, reference.npz)")
    p.add_argument("--threads", metavar="N", type=positive_int, default=None,
                   help="ONNX Runtime intra-op threads (default: the runtime's, all cores)")
    p.add_argument("--samples", metavar="N", type=positive_int, default=None,
                   help="the first N held-out samples only, for a slow host (default: all the bundle holds)")
    p.add_argument("--fp32-atol", metavar="X", type=_positive_float, default=FP32_ATOL,
                   help=f"largest |fp32 logit difference| from x86 accepted (default: {FP32_ATOL:g})")
    p.add_argument("--json", metavar="OUT", required=True, help="the results file (written atomically)")


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def run(args) -> int:
    from ..crosscheck import console_table, crosscheck, read_bundle
    from ..errors import CheckFailed
    from ..fileio import atomic_write_json, check_output_file
    check_output_file(args.json)                          # before any work
    bundle = read_bundle(args.reference)
    doc = crosscheck(args.exports, bundle, threads=args.threads, samples=args.samples, fp32_atol=args.fp32_atol,
                     log=_log)
    atomic_write_json(args.json, doc)
    print(console_table(doc))
    host = doc["host"]
    if host.get("emulated"):
        print(f"host {host.get('cpu_model')} is emulated ({host.get('emulator')}): correctness only, no time here is "
              "a latency")
    print(f"wrote {args.json}")
    if not doc["passed"]:
        raise CheckFailed(f"{len(doc['failures'])} check(s) failed: " + "; ".join(doc["failures"])
                          + f" (results in {args.json})")
    return 0
