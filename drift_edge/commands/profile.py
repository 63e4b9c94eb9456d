"""``drift-edge profile``: where the time of a deployed variant goes, layer by layer, int8 against
fp32, through the runtime's own profiler in a fresh process."""
from __future__ import annotations

from pathlib import Path

from ._common import add_arch, add_json, add_preset, add_trust_code, int_range

NAME = "profile"
HELP = ("per-layer time of deployed variants (ONNX Runtime, OpenVINO, TorchScript, ExecuTorch profilers), "
        "int8 against fp32 and runtime against runtime")
DESCRIPTION = HELP + (
    ". Each (artifact, threads) runs in a fresh process: the deploy session's p50 first (as bench times it), "
    "then the runtime's profiler on the same verified artifact. Nodes are mapped to the model's layers "
    "(stream, stage, block, band-ratio front-end, differential branch, head); fp32 and int8 line up per group "
    "with the precision and kernel each ran, ONNX Runtime's per-layer SQNR, and the host's int8 peak. "
    "Writes reports/profile-<preset>-<timestamp>.json and reports/latest-profile.json, which the report reads.")


def add_arguments(p):
    p.add_argument("--exports", metavar="DIR", default="exports",
                   help="export root holding <preset>/<arch>/manifest.json (default: exports)")
    add_preset(p)
    add_arch(p, default="drift")
    p.add_argument("--runtime", default="onnxruntime,openvino",
                   help="runtimes, comma separated (default: onnxruntime,openvino; torchscript and executorch "
                        "have profilers too)")
    p.add_argument("--precision", default="fp32,int8-static", help="precisions (default: fp32,int8-static)")
    p.add_argument("--threads", default="1", help="thread counts, comma separated (default: 1)")
    p.add_argument("--runs", type=int_range(1, 1000), default=30, help="profiled runs per variant (default: 30)")
    p.add_argument("--pin", action="store_true", help="pin each worker to the first N cores (N = threads)")
    p.add_argument("--no-peaks", action="store_true",
                   help="skip the host's GEMM peak measurement (about 10 s per thread count) and its analysis")
    p.add_argument("--no-sqnr", action="store_true", help="skip ONNX Runtime's per-layer SQNR")
    p.add_argument("--reports", metavar="DIR", default="reports",
                   help="also write profile-<preset>-<timestamp>.json and latest-profile.json here "
                        "(default: reports; '' to skip)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_trust_code(p)
    add_json(p)


def run(args) -> int:
    import sys

    from ..bench.plan import parse_threads
    from ..errors import BadInput, InternalError, reported_bad_input
    from ..fileio import check_output_file, write_results
    from ..profile import run_profile
    from ..profile.tables import render
    threads = parse_threads(args.threads)
    if args.json:
        check_output_file(args.json)
    if args.reports:
        check_output_file(Path(args.reports) / "latest-profile.json", flag="--reports")
    doc = run_profile(exports=args.exports, preset=args.preset, archs=args.arch, runtimes=args.runtime,
                      precisions=args.precision, threads=threads, runs=args.runs, pin=args.pin,
                      peaks=not args.no_peaks, sqnr=not args.no_sqnr, progress=not args.no_progress,
                      allow_code=args.trust_code)
    print(render(doc))
    if any(p.get("weights") == "random-init" for p in doc["profiles"]):
        print("NOTE: RANDOM-INIT weights: per-layer times are real, SQNR has no accuracy meaning", file=sys.stderr)
    if doc["failed"] and not doc["profiles"] and all(reported_bad_input(f.get("error")) for f in doc["failed"]):
        # a runtime this host cannot use: nothing profiled, nothing written
        raise BadInput(f"no variant could be profiled: {doc['failed'][0]['error']}")
    for path in write_results(doc, "profile", args.preset, args.json, args.reports):
        print(f"wrote {path}")
    if doc["failed"] and not doc["profiles"]:
        raise InternalError(f"no variant could be profiled; first error: {doc['failed'][0]['error']}")
    return 0
