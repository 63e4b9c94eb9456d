"""``drift-edge check``: measure what a device profile asks (or read results) and hold it to
the profile's budgets. Exit 0 all hold, 1 a budget broken, 2 bad profile or input."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import BadInput
from ._common import add_json, add_trust_code, non_negative_float

NAME = "check"
HELP = "hold measured latency and accuracy to a profile's budgets (exit 1 naming a broken one)"
DESCRIPTION = HELP + (". Breaches are re-measured (only those variants) and judged on the median over rounds. "
                      "--calibrate writes measured values plus a margin into a profile.")


def add_arguments(p):
    p.add_argument("--profile", required=True, metavar="NAME|PATH",
                   help="profiles/<NAME>.toml or a path to a profile TOML")
    p.add_argument("--results", metavar="JSON", default=None,
                   help="judge these bench results instead of measuring (no re-measurement)")
    p.add_argument("--exports", metavar="DIR", default="exports", help="export root (default: exports)")
    p.add_argument("--quick", action="store_true", help="quick measurement settings (1 round) instead of the profile's")
    p.add_argument("--calibrate", action="store_true",
                   help="write measured values x (1 + --margin) into a profile as absolute budgets")
    p.add_argument("--margin", type=non_negative_float, default=0.25, help="calibration margin (default: 0.25)")
    p.add_argument("--out", metavar="PATH", default=None,
                   help="where --calibrate writes (default: the profile itself when it says calibrate_on_device)")
    p.add_argument("--reports", metavar="DIR", default="reports",
                   help="also write latest-check.json here (default: reports; '' to skip)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--require-signed", action="store_true",
                   help="with --results: accept only results signed with the shared key in $DRIFT_EDGE_RESULTS_KEY "
                        "(what bench writes when it is set), for results measured elsewhere")
    add_trust_code(p)
    add_json(p)


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def run(args) -> int:
    from ..bench.schema import validate_results
    from ..check import (
        FAIL,
        calibrate,
        check,
        exit_code,
        failure_summary,
        format_verdicts,
        host_class_notes,
        measure_profile,
        missing_summary,
        outcome,
        records,
        unjudged_latency,
        write_profile,
    )
    from ..errors import CheckFailed
    from ..fileio import atomic_write_json
    from ..profiles import load_profile

    from ..fileio import check_output_file
    profile = load_profile(args.profile)
    out = None
    if not 0 <= args.margin < 10:
        raise BadInput(f"--margin must be in [0, 10), got {args.margin}")
    if args.calibrate:
        if args.results:
            raise BadInput("--calibrate measures on this device; it does not take --results")
        out = Path(args.out) if args.out else (profile.path if profile.calibrate_on_device else None)
        if out is None:
            raise BadInput(f"profile {profile.path} is not marked calibrate_on_device; give --out PATH")
        # before any measurement: never into an export, never over a file drift-edge did not write,
        # except the profile itself where it says calibrate_on_device (it asks to be rewritten)
        itself = profile.calibrate_on_device and Path(out).resolve() == Path(profile.path).resolve()
        check_output_file(out, flag="--out", force=itself)
    elif args.out:
        raise BadInput("--out is where --calibrate writes a profile; give --calibrate or leave --out out")
    if args.require_signed and not args.results:
        raise BadInput("--require-signed checks results measured elsewhere: give --results JSON")
    if args.json:
        check_output_file(args.json)
    if args.reports:
        check_output_file(Path(args.reports) / "latest-check.json", flag="--reports")
    remeasure = None
    if args.results:
        from ..fileio import read_json_file
        doc = read_json_file(args.results, "results")
        if args.require_signed:
            from ..trust import require_signed_results
            require_signed_results(doc, f"results {args.results}")
        errs = validate_results(doc, args.results)
        if errs:
            raise BadInput(f"{errs[0]}" + (f" (+{len(errs) - 1} more problems)" if len(errs) > 1 else ""))
        from ..catalog import label_emulated
        label_emulated(doc)          # the records of an emulated host say so in the JSON check writes
        from ..check import exports_at_hand, stale_records
        stale = stale_records(doc, args.exports)
        if stale:
            raise BadInput(f"results {args.results}: {stale[0]}" + (f" (+{len(stale) - 1} more)" if len(stale) > 1 else "")
                           + "; these numbers describe other files: re-measure with `drift-edge check` (no --results)")
        if not exports_at_hand(doc, args.exports):
            _log(f"NOTE: no export under {args.exports} matches these results, so their files were compared with no "
                 "manifest (give --exports DIR to compare them)"
                 + ("" if args.require_signed else "; they are judged as given, unsigned unless --require-signed "
                                                   "checks their signature"))
        got = {r.preset for r in records(doc)}
        if got - {profile.preset}:
            raise BadInput(f"results {args.results} are for preset {', '.join(sorted(map(str, got)))}, "
                           f"profile {profile.name} asks for {profile.preset}")
    else:
        doc, remeasure = measure_profile(profile, exports=args.exports, quick=args.quick, allow_code=args.trust_code,
                                         progress=not args.no_progress)

    if args.calibrate:
        raw = calibrate(profile, doc, args.margin)
        header = (f"# drift-edge profile {profile.name}: calibrated on {doc['host'].get('cpu_model')} by\n"
                  f"# `drift-edge check --profile {args.profile} --calibrate --margin {args.margin:g}`.\n"
                  "# Absolute budgets = measured median over rounds x (1 + margin); relative and accuracy\n"
                  "# budgets are kept from the source profile.\n")
        write_profile(raw, out, header)
        print(f"wrote calibrated profile {out} ({sum(1 for b in raw['budgets'] if b.get('source') == 'calibrated')} "
              f"absolute budgets, margin {args.margin:g})")

    from ..check import measure_accuracy
    measure_accuracy(profile, doc, args.exports, log=_log, allow_code=args.trust_code)
    verdicts, doc = check(profile, doc, remeasure=remeasure, log=_log)
    print(f"profile {profile.name} ({profile.path}): preset {profile.preset}, threads "
          f"{','.join(map(str, profile.threads))}, {doc['host'].get('cpu_model')}")
    measured = records(doc)
    if any(r.injected_delay_ms for r in measured):
        _log("NOTE: DRIFT_EDGE_INJECT_DELAY_MS injected a delay into some variants (test/diagnostic hook)")
    if any(r.weights == "random-init" for r in measured):
        _log("NOTE: RANDOM-INIT weights in the measured exports: latency budgets hold, accuracy ones say nothing")
    print(format_verdicts(verdicts))
    for line in host_class_notes(profile, doc, verdicts):
        (_log if line.startswith("WARNING") else print)(line)
    doc["verdicts"] = [v.to_dict() for v in verdicts]
    doc["profile"] = {"name": profile.name, "path": str(profile.path)}
    unjudged = unjudged_latency(profile, doc, verdicts)
    failure = outcome(verdicts, unjudged)
    doc["check_exit_code"] = exit_code(verdicts, unjudged)
    if unjudged:
        doc["unjudged_latency"] = unjudged
    from ..trust import sign_results
    doc = sign_results(doc)
    if args.json:
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    if args.reports:
        atomic_write_json(Path(args.reports) / "latest-check.json", doc)
    if failure is BadInput:
        raise BadInput(missing_summary(verdicts))
    if failure is CheckFailed:
        broken = [failure_summary(verdicts)] if any(v.verdict == FAIL for v in verdicts) else []
        raise CheckFailed("; ".join(broken + ([unjudged] if unjudged else [])))
    from ..check import inconclusive_summary
    note = inconclusive_summary(verdicts)
    if note:
        print(note)
        print(f"the other budget(s) of profile {profile.name} hold; nothing failed")
    else:
        print(f"all {len(verdicts)} budget(s) of profile {profile.name} hold")
    return 0
