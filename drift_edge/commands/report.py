"""``drift-edge report``: bench results (one or more hosts) + export manifests -> reports/<name>/."""
from __future__ import annotations

from pathlib import Path

from ._common import add_force

NAME = "report"
HELP = "merge bench results with export manifests into a markdown + self-contained HTML report with plots"
DESCRIPTION = (
    "Merge one or more bench result files (from one or several machines; results are kept per host) "
    "with the export manifests, and write <out>/<name>/ atomically: report.md, index.html (self-contained: "
    "inline CSS, embedded PNGs, works offline), results.json (merged) and PNG plots. With --profiles, "
    "recommend per profile the fastest variant that meets its latency budget and accuracy tolerance.")


def add_arguments(p):
    from ..report import DEFAULT_RESULTS
    p.add_argument("--results", metavar="JSON", nargs="+", action="extend", default=None,
                   help=f"bench results file(s) from `drift-edge bench --json` (default: {DEFAULT_RESULTS})")
    p.add_argument("--exports", metavar="DIR", default=None,
                   help="export folder with <preset>/<arch>/manifest.json (default: exports, if present)")
    p.add_argument("--out", metavar="DIR", default="reports", help="parent folder of the report (default: reports)")
    p.add_argument("--name", default=None,
                   help="report folder name (default: <preset>-<date>, e.g. tiny-2025-01-31)")
    p.add_argument("--robustness", metavar="JSON", default="reports/latest-robustness.json",
                   help="drift-edge robustness results to include when they are for a benchmarked preset "
                        "(default: reports/latest-robustness.json, if present)")
    p.add_argument("--profile-results", metavar="JSON", default="reports/latest-profile.json",
                   help="drift-edge profile results for the section 'Why int8 buys N x here', when they are for a "
                        "benchmarked preset (default: reports/latest-profile.json, if present)")
    p.add_argument("--crosscheck", metavar="JSON", default="reports/latest-crosscheck.json",
                   help="drift-edge-deploy crosscheck results (x86-exported ONNX artifacts on an Arm CPU's kernels) for "
                        "the section 'On the Arm target' (default: reports/latest-crosscheck.json, if present)")
    p.add_argument("--profiles", metavar="NAME[,NAME...]", default=None,
                   help="profiles (names under profiles/ or TOML paths) to recommend a variant for")
    add_force(p)


def _check_results(paths) -> None:
    """Every results file readable and of the bench schema's types (one line naming the field)."""
    from ..bench.schema import require_valid_results
    from ..errors import BadInput
    from ..fileio import read_json_file
    for p in paths:
        if not Path(p).exists():
            raise BadInput(f"bench results {p} not found; run `drift-edge bench` or give --results")
        doc = read_json_file(p, "bench results")
        require_valid_results(doc, f"bench results {p}", complete=False)


def run(args) -> int:
    from ..report import DEFAULT_RESULTS, build_report
    from ..report.constraints import resolve_profiles

    results = args.results or [DEFAULT_RESULTS]
    exports = args.exports
    if exports is None and Path("exports").is_dir():
        exports = "exports"
    profiles = [s.strip() for s in args.profiles.split(",") if s.strip()] if args.profiles else None
    _check_results(results)                      # every input, before anything is written
    if profiles:
        resolve_profiles(profiles)
    if args.name is not None:
        from ..fileio import check_output_dir
        from ..report.build import _check_name
        check_output_dir(Path(args.out) / _check_name(args.name), force=args.force, flag="--out/--name")
    out = build_report(results, exports, args.out, args.name, profiles=profiles, robustness=args.robustness,
                       force=args.force, profile_results=args.profile_results, crosscheck=args.crosscheck)
    print(f"wrote report {out}/ (report.md, index.html, results.json, plots)")
    print(f"open it: file://{(out / 'index.html').resolve()}")
    return 0
