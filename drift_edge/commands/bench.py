"""``drift-edge bench``: latency of every exported variant across thread counts, each
(artifact, thread count) in a fresh subprocess, in interleaved rounds."""
from __future__ import annotations

import sys
from pathlib import Path

from .. import catalog
from ..bench.rounds import MAX_ROUNDS
from ._common import add_arch, add_json, add_preset, add_trust_code, int_range

NAME = "bench"
HELP = "time exported variants (torch eager, TorchScript, ONNX Runtime; fp32/int8) across thread counts"
DESCRIPTION = HELP + (
    ". Each (artifact, threads) runs in a fresh subprocess with OMP/MKL/OpenBLAS threads set before the "
    "runtime loads; rounds interleave variants. Results: a table, --json PATH, and "
    "reports/bench-<preset>-<timestamp>.json + reports/latest-bench.json.")


def add_common_measure_args(p) -> None:
    """Measurement flags shared with ``drift-edge check``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", dest="mode", action="store_const", const="quick",
                   help="short measurement: 1 round, >= 10 runs and 0.1 s per variant")
    g.add_argument("--thorough", dest="mode", action="store_const", const="thorough",
                   help="long measurement: 5 rounds, >= 100 runs and 2 s per variant")
    p.add_argument("--rounds", type=int_range(1, MAX_ROUNDS), default=None,
                   help=f"override the number of interleaved rounds (1..{MAX_ROUNDS}; each round starts one process "
                        "per variant and thread count)")
    p.add_argument("--pin", action="store_true", help="pin each worker to the first N cores (N = threads)")
    p.add_argument("--spin", choices=("on", "off"), default="on",
                   help="ONNX Runtime intra-op thread spinning (session.intra_op.allow_spinning; default on)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def add_arguments(p):
    p.add_argument("--exports", metavar="DIR", default="exports",
                   help="export root holding <preset>/<arch>/manifest.json (default: exports)")
    add_preset(p)
    add_arch(p)
    p.add_argument("--runtime", default=None,
                   help=f"runtimes, comma separated, of {','.join(catalog.runtimes())} (default: all)")
    p.add_argument("--precision", default=None, help="fp32,int8-dynamic,int8-static (default: all)")
    p.add_argument("--threads", default=None,
                   help="thread counts, comma separated (default: 2 where $CI is set, else 1,2)")
    p.add_argument("--batch", type=int_range(1, 65536), default=1, help="batch size (default: 1)")
    p.add_argument("--random-init", action="store_true",
                   help="bench eager torch fp32 with untrained weights (no exports needed); labelled random-init")
    p.add_argument("--reports", metavar="DIR", default="reports",
                   help="also write bench-<preset>-<timestamp>.json and latest-bench.json here "
                        "(default: reports; '' to skip)")
    add_common_measure_args(p)
    p.set_defaults(mode="default")
    add_trust_code(p)
    add_json(p)


def run(args) -> int:
    from ..bench.plan import parse_threads
    from ..bench.runner import format_table, run_bench, save_results
    from ..errors import BadInput, InternalError, reported_bad_input
    from ..fileio import check_output_file
    threads = parse_threads(args.threads) if args.threads is not None else None
    if args.json:                      # every output path is acceptable before the first measurement
        check_output_file(args.json)
    if args.reports:
        check_output_file(Path(args.reports) / "latest-bench.json", flag="--reports")
    doc = run_bench(exports=args.exports, preset=args.preset, archs=args.arch, runtimes=args.runtime,
                    precisions=args.precision, threads=threads, batch=args.batch, mode=args.mode,
                    rounds=args.rounds, pin=args.pin, spin=args.spin == "on", random_init=args.random_init,
                    progress=not args.no_progress, allow_code=args.trust_code)
    print(format_table(doc))
    if any(r["weights"] == "random-init" for r in doc["results"]):
        print("NOTE: RANDOM-INIT weights in some records (weights='random-init'): latencies only, "
              "no accuracy meaning", file=sys.stderr)
    for s in doc.get("skipped", []):
        print(f"skipped {s['arch']} {s['runtime']}:{s['precision']} ({s['status']}: {s['reason']})", file=sys.stderr)
    failed = [r for r in doc["results"] if r.get("status") == "failed-bench"]
    nothing = bool(failed) and len(failed) == len(doc["results"])
    if nothing and all(reported_bad_input(r.get("error")) for r in failed):
        # every variant refused what this host could not load (a runtime not installed): the user's to
        # fix, and nothing was measured, so no results file is written
        raise BadInput(f"no variant could be measured: {failed[0]['arch']} {failed[0]['runtime']}:"
                       f"{failed[0]['precision']}: {failed[0].get('error')}")
    for path in save_results(doc, args.json, args.reports or None):
        print(f"wrote {path}")
    if nothing:
        # nothing could be measured, and not for a reason the user can fix: not a failed check (1)
        raise InternalError(f"no variant could be measured ({len(failed)} failed); first error: "
                            f"{failed[0]['arch']} {failed[0]['runtime']}:{failed[0]['precision']}: "
                            f"{failed[0].get('error')}")
    return 0
