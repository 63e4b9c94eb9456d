"""Budgets against bench results, one :class:`~drift_edge.records.Verdict` per (budget, arch,
variant, thread count): latency on the median over rounds, accuracy on the paired counts check
measured itself, int8 coverage from the export's census, and host classes (a budget stated for
other classes is measured and shown, never judged)."""
from __future__ import annotations

from ..bench.schema import BenchRecord
from ..bench.stats import median
from ..errors import EXIT_OK, BadInput, CheckFailed, DriftEdgeError
from ..profiles import Budget, Profile
from ..records import Verdict

PASS, FAIL, MISSING, NA = "pass", "FAIL", "missing", "n/a"
#: a budget stated for other host classes only: measured and shown, never judged (exit 0)
NO_BUDGET = "no budget for host class"
#: an accuracy drop beyond the budget that the held-out set cannot establish: printed and
#: explained, never a failed check (exit 0)
INCONCLUSIVE = "inconclusive"
PAIRED = ("both_right", "b", "c", "both_wrong")     # the 2x2 table of drift_edge.retention


def records(doc: dict) -> list[BenchRecord]:
    """The bench records of a results document (:meth:`BenchRecord.from_dict`)."""
    return [BenchRecord.from_dict(r) for r in doc.get("results", [])]


def _index(doc: dict) -> dict[tuple, BenchRecord]:
    """The records of ``doc`` by their own key, ``(arch, runtime, precision, threads)``."""
    return {r.key: r for r in records(doc)}


def round_metric(rec: BenchRecord, metric: str) -> float | None:
    """Median over rounds of p50 or p90 (falls back to the pooled value); ``best``: the lowest
    round p50 (profiles.RELATIVE_METRICS)."""
    if metric == "best":
        return min(rec.round_p50_ms) if rec.round_p50_ms else rec.p50_ms
    rounds = getattr(rec, f"round_{metric}_ms") or []
    if rounds:
        return median(rounds)
    return getattr(rec, f"{metric}_ms")


def _verdict(budget: Budget, arch, variant, threads, metric, limit, measured, unit, **details) -> Verdict:
    """The verdict of ``measured`` against ``limit`` (missing where nothing was measured), with the
    ``details`` it states (:data:`drift_edge.records.VERDICT_DETAILS`)."""
    if measured is None:
        status = MISSING
        margin = None
    else:
        status = PASS if measured <= limit else FAIL
        margin = (limit - measured) / limit if limit else None
    runtime, precision = variant
    return Verdict(budget=budget.label, kind=budget.kind, arch=arch, runtime=runtime, precision=precision,
                   threads=threads, metric=metric, budget_value=limit, measured=measured, unit=unit, margin=margin,
                   verdict=status, source=budget.source).updated(**details)


def evaluate(profile: Profile, doc: dict) -> list[Verdict]:
    """One verdict per (budget, arch, variant, threads) the profile asks for, on the host class of
    the results (``doc["host"]``). A budget that names host classes holds only for those; where
    every budget of one name is stated for other classes, the measurement is still shown, as
    :data:`NO_BUDGET` (not judged by another class's numbers, never a failure)."""
    from ..hostinfo import host_class_of
    cls = host_class_of(doc.get("host"))
    out = []
    groups: dict[str, list[Budget]] = {}
    for b in profile.budgets:
        groups.setdefault(b.label, []).append(b)
    for b in profile.budgets:
        if b.holds_for(cls):
            out += _budget_verdicts(b, doc)
        elif groups[b.label][0] is b and not any(o.holds_for(cls) for o in groups[b.label]):
            stated = sorted({c for o in groups[b.label] for c in (o.host_classes or ())})
            for v in _budget_verdicts(b, doc):
                out.append(v.updated(verdict=NO_BUDGET, budget_value=None, margin=None, host_class=cls,
                                     note=f"no budget for host class {cls}: stated for {', '.join(stated)} only; "
                                          "measured, not judged"))
    return [v if "host_class" in v.stated else v.updated(host_class=cls) for v in out]


def _budget_verdicts(b: Budget, doc: dict) -> list[Verdict]:
    idx = _index(doc)
    host = doc.get("host", {})
    out = []
    for arch in b.archs:
        for var in b.variants:
            if b.kind == "coverage":
                out += _coverage_verdicts(b, arch, var, idx)
                continue
            if b.kind == "accuracy":
                out.append(_accuracy_verdict(b, arch, var, _any_threads(idx, arch, var)))
                continue
            for t in b.threads:
                r = idx.get((arch, *var, t))
                if b.kind == "absolute":
                    for metric in ("p50", "p90"):
                        limit = getattr(b, f"{metric}_ms")
                        if limit is None:
                            continue
                        out.append(_with_status(_verdict(b, arch, var, t, metric, limit,
                                                         None if r is None else round_metric(r, metric),
                                                         "ms"), r))
                else:
                    ratio, ref_val, meas = None, None, None
                    if r is not None:
                        meas = round_metric(r, b.metric)
                        if b.reference == "gemm":
                            ref_val = (host.get("gemm_unit_ms") or {}).get(str(t))
                        else:
                            rr = idx.get((arch, *b.reference.split(":"), t))
                            ref_val = None if rr is None else round_metric(rr, b.metric)
                        if meas is not None and ref_val:
                            ratio = meas / ref_val
                    v = _with_status(_verdict(b, arch, var, t, b.metric, b.max_ratio, ratio, "x",
                                              reference=b.reference, measured_ms=meas,
                                              reference_ms=ref_val), r)
                    out.append(v)
    if b.kind in ("absolute", "relative"):
        out = [_off_target(v, idx, host) for v in out]
    if b.host_classes is not None:
        out = [v.updated(host_classes=tuple(b.host_classes)) for v in out]
    return out


def _off_target(v: Verdict, idx: dict, host: dict) -> Verdict:
    """A latency measured off its runtime's target CPU (an ExecuTorch ``.pte`` timed on x86) or on
    an emulated host is shown, never judged: :data:`NO_BUDGET`, with the record's label (else the
    host's, drift_edge.catalog.host_latency_note) as the reason."""
    from ..catalog import host_latency_note
    if v.verdict not in (PASS, FAIL):
        return v
    r = idx.get((v.arch, v.runtime, v.precision, v.threads))
    note = (r.latency_note if r is not None else None) or host_latency_note(v.runtime, host)   # emulated, off-target
    if not note:
        return v
    return v.updated(verdict=NO_BUDGET, margin=None,
                     note=f"measured off target ({note}): a latency budget of {v.runtime} is judged only on results "
                          "from its target CPU (bench it there and give those results)")


def paired_counts(retention) -> tuple[int, int, int, int] | None:
    """``(both_right, b, c, both_wrong)`` of a record's ``retention`` (drift_edge.retention), or
    None where it has no complete table (random-init weights, an older results file)."""
    if not isinstance(retention, dict):
        return None
    cells = tuple(retention.get(k) for k in PAIRED)
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in cells) or sum(cells) == 0:
        return None
    return cells


def _any_threads(idx: dict[tuple, BenchRecord], arch: str, var) -> BenchRecord | None:
    """The first record of ``arch`` ``var`` at any thread count (what an export's census and
    accuracy are the same for)."""
    return next((r for (a, rt, pr, _), r in idx.items() if (a, rt, pr) == (arch, *var)), None)


def _accuracy_verdict(b: Budget, arch: str, var, r: BenchRecord | None) -> Verdict:
    """An accuracy budget judged like the export judges its tolerance (drift_edge.retention.verdict)
    on the paired counts check measured (``retention_measured``): within the budget -> pass;
    beyond it and significantly so (the 95 % interval of the drop above the budget and exact
    McNemar p < 0.05) -> FAIL; beyond it but not significantly -> inconclusive (exit 0,
    explained). Not measured: missing (exit 2), with the manifest's claim in the note."""
    from ..retention import Judgement
    tol = float(b.max_drop_pts)
    status = None if r is None else r.status
    if r is not None and r.weights == "random-init":
        return _verdict(b, arch, var, None, "accuracy_drop", tol, None, "pts", status=status).updated(
            verdict=NA, note="random-init weights: accuracy retention is not meaningful")
    cells = None if r is None else paired_counts(r.retention_measured)
    claimed = None if r is None else paired_counts(r.retention)
    if cells is None:
        v = _verdict(b, arch, var, None, "accuracy_drop", tol, None, "pts", status=status, rule="measured")
        if r is not None:
            v = v.updated(note="not measured by check: accuracy budgets are judged on the variant's own predictions on "
                               "the export's held-out samples (give --exports DIR with this export), never on the "
                               "manifest's claim"
                               + (f" (which says {100.0 * (claimed[1] - claimed[2]) / sum(claimed):.2f} pts)"
                                  if claimed else ""))
        return v
    j = Judgement.of_table(*cells, tolerance_pts=tol)
    v = _verdict(b, arch, var, None, "accuracy_drop", tol, j.drop_pts, "pts", status=status, rule="interval",
                 n=j.n, b=j.b, c=j.c, drop_ci_pts=tuple(j.drop_ci_pts), mcnemar_p=j.mcnemar_p)
    v = v.updated(source="measured by check",
                  verdict={"ok": PASS, "failed-tolerance": FAIL}.get(j.verdict, INCONCLUSIVE))
    if claimed is not None:
        v = v.updated(claimed_drop_pts=100.0 * (claimed[1] - claimed[2]) / sum(claimed))
    if j.verdict == "inconclusive":
        v = v.updated(n_to_decide=j.n_to_decide)
    if j.verdict != "ok":
        v = v.updated(note=j.explain(against="budget", inconclusive_means=", so it does not fail the check"))
    return v


def _coverage_verdicts(b: Budget, arch: str, var, idx: dict) -> list[Verdict]:
    """How much of the graph really runs in int8, from the export's census (carried on every bench
    record of the variant): the int8 share of the MACs, and the float convolutions ONNX Runtime's
    optimised graph keeps that the accuracy fallback did not ask for."""
    r = _any_threads(idx, arch, var)
    out = []
    if b.min_int8_mac_share is not None:
        share = None if r is None else r.int8_mac_share
        # judged as the float share <= 1 - min, so "measured <= budget" holds for every verdict
        v = _verdict(b, arch, var, None, "float_mac_share", 1.0 - b.min_int8_mac_share,
                     None if share is None else 1.0 - share, "share")
        out.append(v)
    if b.max_float_convs is not None:
        n = None if r is None else r.float_conv_unexpected
        out.append(_verdict(b, arch, var, None, "float_convs", float(b.max_float_convs),
                            None if n is None else float(n), "convs"))
    if r is None:
        return [v.updated(note="no bench record of this variant") for v in out]
    return [v.updated(note="the export records no int8 census for this artifact") if v.measured is None else v
            for v in out]


def _with_status(v: Verdict, r: BenchRecord | None) -> Verdict:
    if r is None:
        return v
    v = v.updated(status=r.status, noisy=r.noisy, rounds=len(r.round_p50_ms or []))
    if r.status == "failed-bench":
        v = v.updated(verdict=FAIL, note=f"could not be measured: {r.error}")
    return v


#: the budget kinds that hold a latency (judged on timings, per host class)
LATENCY_KINDS = ("absolute", "relative")


def host_record_blank(host) -> bool:
    """Whether a results file's ``host`` block cannot say which CPU measured it: missing, no CPU
    model, or no ISA flags (a blanked record). A real host of no known class (an x86 without
    AVX2) still records its model and every flag, as False."""
    if not isinstance(host, dict):
        return True
    isa = host.get("isa")
    flags = [v for v in isa.values() if isinstance(v, bool)] if isinstance(isa, dict) else []
    return not flags or not str(host.get("cpu_model") or "").strip()


def unjudged_latency(profile: Profile, doc: dict, verdicts: list[Verdict]) -> str | None:
    """Why a check that holds latency budgets judged none it should have, in one line, or None.

    A check whose profile states latency budgets is not a pass when (a) the results carry no
    usable host record, so no class-scoped budget can be matched to the CPU that measured, or
    (b) no latency verdict was judged at all (every budget stated for other host classes, or
    measured off its target). ``check`` exits 1 with this line, unless the profile sets
    ``allow_unjudged_latency = true`` on purpose. A profile with no latency budget (``ci-tiny``)
    is never affected."""
    latency = [b for b in profile.budgets if b.kind in LATENCY_KINDS]
    if not latency or profile.allow_unjudged_latency:
        return None
    scoped = sorted({b.label for b in latency if b.host_classes is not None})
    if scoped and host_record_blank(doc.get("host")):
        return (f"nothing judged for this CPU: the results carry no host record (CPU model and ISA flags), so "
                f"the {len(scoped)} latency budget(s) stated per host class ({'; '.join(scoped[:3])}"
                f"{' ...' if len(scoped) > 3 else ''}) cannot be matched to the CPU that measured; re-measure with "
                "`drift-edge check` or `drift-edge bench --json` (both record the host)")
    judged = [v for v in verdicts if v.kind in LATENCY_KINDS and v.verdict in (PASS, FAIL)]
    if judged:
        return None
    from ..hostinfo import host_class_of
    cls = host_class_of(doc.get("host"))
    stated = sorted({c for b in latency for c in (b.host_classes or ())})
    return (f"nothing judged: profile {profile.name} holds {len(latency)} latency budget(s), and none of them "
            f"applies to these results (host class {cls}"
            + (f"; the budgets are stated for {', '.join(stated)}" if stated else "")
            + "): measure on a host of a class the profile states, add budgets for this class (or a floor "
              "without host_class), or set allow_unjudged_latency = true in the profile if that is intended")


def outcome(verdicts: list[Verdict], unjudged: str | None = None) -> type[DriftEdgeError] | None:
    """The error a check ends with: BadInput where a budget could not be evaluated, CheckFailed
    where one broke or nothing was judged that should have been (:func:`unjudged_latency`), None
    when every budget holds. The exit code is the class's (drift_edge.errors), never a number here."""
    if any(v.verdict == MISSING for v in verdicts):
        return BadInput
    return CheckFailed if unjudged or any(v.verdict == FAIL for v in verdicts) else None


def exit_code(verdicts: list[Verdict], unjudged: str | None = None) -> int:
    """The exit code of :func:`outcome` (what a results file records as ``check_exit_code``)."""
    failure = outcome(verdicts, unjudged)
    return EXIT_OK if failure is None else failure.exit_code
