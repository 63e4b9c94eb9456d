"""Budgets against bench results: verdicts, re-measurement of breaches, calibration.

Every latency verdict uses the median over rounds (``round_p50_ms`` / ``round_p90_ms`` of a
record), so one disturbed round cannot fail a budget; a breach is re-measured (only the
variants involved, ``measure.remeasure_rounds`` more rounds) and judged on the median over all
rounds before it fails.

Accuracy budgets are judged on what ``check`` measured itself (:func:`measure_accuracy`: the
variant through the deploy session on the export's held-out samples, against fp32 PyTorch,
stored as ``retention_measured``), never on the figure the manifest claims (``retention``, shown
beside it): through :func:`drift_edge.retention.verdict` at ``max_drop_pts`` on the paired counts
(both_right, b, c, both_wrong): within the budget -> pass; beyond it and significantly so ->
FAIL (exit 1); beyond it but not significantly -> ``inconclusive``, printed with the drop's
interval, the McNemar p and the samples that would decide, and not a failure (exit 0). With no
measurement (the export is not at hand) the budget is ``missing`` (exit 2); random-init weights
give ``n/a``.
"""
from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path
from typing import Callable

from .bench.stats import StopRule, get_mode, median
from .errors import BadInput
from .profiles import Budget, Profile
from .records import Verdict

PASS, FAIL, MISSING, NA = "pass", "FAIL", "missing", "n/a"
#: a budget stated for other host classes only: measured and shown, never judged (exit 0)
NO_BUDGET = "no budget for host class"
#: an accuracy drop beyond the budget that the held-out set cannot establish: printed and
#: explained, never a failed check (exit 0)
INCONCLUSIVE = "inconclusive"
PAIRED = ("both_right", "b", "c", "both_wrong")     # the 2x2 table of drift_edge.retention


def _index(doc: dict) -> dict:
    return {(r["arch"], r["runtime"], r["precision"], r["threads"]): r for r in doc.get("results", [])}


def round_metric(rec: dict, metric: str) -> float | None:
    """Median over rounds of p50 or p90 (falls back to the pooled value); ``best``: the lowest
    round p50 (profiles.RELATIVE_METRICS)."""
    if metric == "best":
        rounds = rec.get("round_p50_ms") or []
        return min(rounds) if rounds else rec.get("p50_ms")
    rounds = rec.get(f"round_{metric}_ms") or []
    if rounds:
        return median(rounds)
    return rec.get(f"{metric}_ms")


def _v(variant) -> str:
    return ":".join(variant)


def _verdict(b: Budget, arch, variant, threads, metric, limit, measured, unit, **extra) -> dict:
    if measured is None:
        status = MISSING
        margin = None
    else:
        status = PASS if measured <= limit else FAIL
        margin = (limit - measured) / limit if limit else None
    return {"budget": b.label, "kind": b.kind, "arch": arch, "variant": _v(variant), "threads": threads,
            "metric": metric, "budget_value": limit, "measured": measured, "unit": unit,
            "margin": margin, "verdict": status, "source": b.source, **extra}


def evaluate(profile: Profile, doc: dict) -> list[Verdict]:
    """One verdict per (budget, arch, variant, threads) the profile asks for, on the host class of
    the results (``doc["host"]``). A budget that names host classes holds only for those; where
    every budget of one name is stated for other classes, the measurement is still shown, as
    :data:`NO_BUDGET` (not judged by another class's numbers, never a failure)."""
    from .hostinfo import host_class_of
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
                v.update(verdict=NO_BUDGET, budget_value=None, margin=None, host_class=cls,
                         note=f"no budget for host class {cls}: stated for {', '.join(stated)} only; "
                              "measured, not judged")
                out.append(v)
    for v in out:
        v.setdefault("host_class", cls)
    return [Verdict.from_dict(v) for v in out]


def _budget_verdicts(b: Budget, doc: dict) -> list[dict]:
    idx = _index(doc)
    host = doc.get("host", {})
    out = []
    for arch in b.archs:
        for var in b.variants:
            if b.kind == "coverage":
                out += _coverage_verdicts(b, arch, var, idx)
                continue
            if b.kind == "accuracy":
                recs = [r for (a, rt, pr, _), r in idx.items() if (a, rt, pr) == (arch, *var)]
                out.append(_accuracy_verdict(b, arch, var, recs[0] if recs else None))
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
    if b.host_classes is not None:
        for v in out:
            v["host_classes"] = list(b.host_classes)
    return out


def paired_counts(retention) -> tuple[int, int, int, int] | None:
    """``(both_right, b, c, both_wrong)`` of a record's ``retention`` (drift_edge.retention), or
    None where it has no complete table (random-init weights, an older results file)."""
    if not isinstance(retention, dict):
        return None
    cells = tuple(retention.get(k) for k in PAIRED)
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in cells) or sum(cells) == 0:
        return None
    return cells


def _accuracy_verdict(b: Budget, arch: str, var, r: dict | None) -> dict:
    """An accuracy budget judged like the export judges its tolerance (drift_edge.retention.verdict)
    on the paired counts check measured (``retention_measured``): within the budget -> pass;
    beyond it and significantly so (the 95 % interval of the drop above the budget and exact
    McNemar p < 0.05) -> FAIL; beyond it but not significantly -> inconclusive (exit 0,
    explained). Not measured: missing (exit 2), with the manifest's claim in the note."""
    from .retention import mcnemar_exact, n_to_decide, paired_difference_ci, verdict
    tol = float(b.max_drop_pts)
    status = None if r is None else r.get("status")
    if r is not None and r.get("weights") == "random-init":
        v = _verdict(b, arch, var, None, "accuracy_drop", tol, None, "pts", status=status)
        v.update(verdict=NA, note="random-init weights: accuracy retention is not meaningful")
        return v
    cells = None if r is None else paired_counts(r.get("retention_measured"))
    claimed = None if r is None else paired_counts(r.get("retention"))
    if cells is None:
        v = _verdict(b, arch, var, None, "accuracy_drop", tol, None, "pts", status=status, rule="measured")
        if r is not None:
            v["note"] = ("not measured by check: accuracy budgets are judged on the variant's own predictions on the "
                         "export's held-out samples (give --exports DIR with this export), never on the manifest's "
                         "claim" + (f" (which says {100.0 * (claimed[1] - claimed[2]) / sum(claimed):.2f} pts)"
                                    if claimed else ""))
        return v
    n11, nb, nc, n00 = cells
    n = sum(cells)
    lo, hi = paired_difference_ci(n11, nb, nc, n00, 0.95)
    p = mcnemar_exact(nb, nc)
    drop = 100.0 * (nb - nc) / n
    v = _verdict(b, arch, var, None, "accuracy_drop", tol, drop, "pts", status=status, rule="interval")
    v.update(n=n, b=nb, c=nc, drop_ci_pts=[100.0 * lo, 100.0 * hi], mcnemar_p=p, source="measured by check")
    if claimed is not None:
        v["claimed_drop_pts"] = 100.0 * (claimed[1] - claimed[2]) / sum(claimed)
    what = (f"drop {drop:.2f} pts, 95 % interval [{100 * lo:.2f}, {100 * hi:.2f}], McNemar p={p:.3g} "
            f"(n={n}, b={nb}, c={nc})")
    ver = verdict(n11, nb, nc, n00, tolerance=tol / 100.0)
    if ver == "ok":
        v["verdict"] = PASS
    elif ver == "failed-tolerance":
        v["verdict"] = FAIL
        v["note"] = f"{what}: significantly beyond the {tol:g} pts budget"
    else:
        nd = n_to_decide(n11, nb, nc, n00, tolerance=tol / 100.0)
        v.update(verdict=INCONCLUSIVE, n_to_decide=nd)
        v["note"] = (f"{what}: beyond the {tol:g} pts budget but not significantly, so it does not fail the check; "
                     + (f"about {nd} held-out samples would decide if the drop is real" if nd else
                        "no practical sample count would decide it"))
    return v


def _coverage_verdicts(b: Budget, arch: str, var, idx: dict) -> list[dict]:
    """How much of the graph really runs in int8, from the export's census (carried on every bench
    record of the variant): the int8 share of the MACs, and the float convolutions ONNX Runtime's
    optimised graph keeps that the accuracy fallback did not ask for."""
    recs = [r for (a, rt, pr, _), r in idx.items() if (a, rt, pr) == (arch, *var)]
    r = recs[0] if recs else None
    out = []
    if b.min_int8_mac_share is not None:
        share = None if r is None else r.get("int8_mac_share")
        # judged as the float share <= 1 - min, so "measured <= budget" holds for every verdict
        v = _verdict(b, arch, var, None, "float_mac_share", 1.0 - b.min_int8_mac_share,
                     None if share is None else 1.0 - share, "share")
        out.append(v)
    if b.max_float_convs is not None:
        n = None if r is None else r.get("float_conv_unexpected")
        out.append(_verdict(b, arch, var, None, "float_convs", float(b.max_float_convs),
                            None if n is None else float(n), "convs"))
    for v in out:
        if r is None:
            v["note"] = "no bench record of this variant"
        elif v["measured"] is None:
            v["note"] = "the export records no int8 census for this artifact"
    return out


def _with_status(v: dict, r: dict | None) -> dict:
    if r is not None:
        v["status"] = r.get("status")
        v["noisy"] = r.get("noisy")
        v["rounds"] = len(r.get("round_p50_ms") or [])
        if r.get("status") == "failed-bench":
            v["verdict"] = FAIL
            v["note"] = f"could not be measured: {r.get('error')}"
    return v


def breached_keys(verdicts: list[Verdict]) -> set[tuple]:
    """(arch, runtime, precision, threads) to re-measure: the breached latency variants and their
    references (the GEMM reference is re-run with them anyway)."""
    keys = set()
    for v in verdicts:
        if v.verdict != FAIL or v.kind in ("accuracy", "coverage"):   # not a timing: nothing to re-measure
            continue
        keys.add((v.arch, *v.runtime_precision, v.threads))
        if v.reference and v.reference != "gemm":
            keys.add((v.arch, *v.reference.split(":"), v.threads))
    return keys


def merge(doc: dict, new: dict) -> dict:
    """Fold re-measured records into ``doc``: rounds are appended, so the median runs over all."""
    idx = _index(doc)
    for r in new.get("results", []):
        k = (r["arch"], r["runtime"], r["precision"], r["threads"])
        old = idx.get(k)
        if old is None:
            doc["results"].append(r)
            continue
        rounds50 = (old.get("round_p50_ms") or []) + (r.get("round_p50_ms") or [])
        rounds90 = (old.get("round_p90_ms") or []) + (r.get("round_p90_ms") or [])
        old.update({kk: vv for kk, vv in r.items() if kk not in ("round_p50_ms", "round_p90_ms")})
        old["round_p50_ms"], old["round_p90_ms"] = rounds50, rounds90
        old["rounds"] = len(rounds50)
        old["remeasured"] = True
    host, nh = doc.setdefault("host", {}), new.get("host", {})
    for key in ("gemm_unit_ms", "gemm_gflops"):
        cur = dict(host.get(key) or {})
        for t, val in (nh.get(key) or {}).items():
            better = min if key == "gemm_unit_ms" else max
            cur[t] = better(cur[t], val) if t in cur else val
        host[key] = cur
    if nh.get("loadavg_after"):
        host["loadavg_after"] = nh["loadavg_after"]
    return doc


def check(profile: Profile, doc: dict, remeasure: Callable[[set], dict] | None = None, log=None) -> tuple[list, dict]:
    """Evaluate; re-measure breaches through ``remeasure(keys) -> results doc`` if given. Every
    variant involved in a breach is re-measured once before the breach can fail: a re-measured
    reference can move a budget it was not breaching at first (its other ratios), so a second pass
    re-measures the variants such a new breach involves that were not re-measured yet."""
    verdicts = evaluate(profile, doc)
    if remeasure is None:
        return verdicts, doc
    failed_once: set = set()
    done: set = set()
    for _ in range(2):
        keys = breached_keys(verdicts) - done
        if not keys:
            break
        if log:
            log(f"{len(keys)} variant(s) breached or involved in a breach; re-measuring them before failing: "
                + ", ".join(f"{a} {rt}:{pr} @{t}" for a, rt, pr, t in sorted(keys)))
        failed_once |= {v.key for v in verdicts if v.verdict == FAIL}
        doc = merge(doc, remeasure(keys))
        done |= keys
        verdicts = evaluate(profile, doc)
    out = []
    for v in verdicts:
        if v.key in failed_once:
            v = v.updated(remeasured=True)
            if v.verdict == PASS:
                v = v.updated(note="breached in the first rounds, held on re-measure (median over all rounds)")
        out.append(v)
    return out, doc


def exit_code(verdicts: list[Verdict]) -> int:
    if any(v.verdict == MISSING for v in verdicts):
        return 2
    return 1 if any(v.verdict == FAIL for v in verdicts) else 0


def _fmt(v, unit):
    if v is None:
        return "-"
    if unit == "share":
        return f"{100 * v:.1f} %"
    if unit == "convs":
        return f"{v:.0f}"
    return f"{v:.3f} ms" if unit == "ms" else f"{v:.3f}x" if unit == "x" else f"{v:.2f} pts"


def format_verdicts(verdicts: list[Verdict]) -> str:
    """The verdict table, then one line per accuracy verdict that needs its reason: inconclusive
    (the interval, McNemar p, the samples that would decide) or FAIL."""
    from .console import verdict_table
    lines = [verdict_table(verdicts, _fmt)]
    for v in verdicts:
        if v.kind == "accuracy" and v.note and v.verdict in (INCONCLUSIVE, FAIL):
            lines.append(f"{v.verdict}: {v.budget} {v.arch} {v.variant}: {v.note}")
    return "\n".join(lines)


def inconclusive_summary(verdicts: list[Verdict]) -> str | None:
    """One line on the inconclusive accuracy verdicts (None when there is none): they do not fail
    the check, but the held-out set is too small to say the drop is within the budget."""
    inc = [v for v in verdicts if v.verdict == INCONCLUSIVE]
    if not inc:
        return None
    return (f"{len(inc)} accuracy budget(s) inconclusive (drop beyond the budget, not significantly; not a "
            "failure): " + "; ".join(f"{v.budget} {v.arch} {v.variant}" for v in inc[:4])
            + (f" (+{len(inc) - 4} more)" if len(inc) > 4 else ""))


def host_class_notes(profile: Profile, doc: dict, verdicts: list[Verdict]) -> list[str]:
    """What the reader must know about the host class: the class that measured, a profile whose
    target class differs from it, and the budgets stated for other classes only (not judged)."""
    from .hostinfo import HOST_CLASS_INFO, host_class_of
    cls = host_class_of(doc.get("host"))
    lines = [f"host class {cls}: {HOST_CLASS_INFO.get(cls, 'fits no class (no class-specific budget applies)')}"]
    if profile.host_class and profile.host_class != cls:
        lines.append(f"WARNING: profile {profile.name} targets host class {profile.host_class}, but these results "
                     f"were measured on a {cls} host; its budgets describe another CPU class")
    nob = sorted({v.budget for v in verdicts if v.verdict == NO_BUDGET})
    if nob:
        lines.append(f"{len(nob)} budget(s) have no value for host class {cls} (measured and shown, not judged): "
                     + "; ".join(nob[:6]) + (f" (+{len(nob) - 6} more)" if len(nob) > 6 else ""))
    return lines


def failure_summary(verdicts: list[Verdict]) -> str:
    bad = [v for v in verdicts if v.verdict == FAIL]
    parts = []
    for v in bad[:4]:
        ref = f" of {v.reference}" if v.reference else ""
        parts.append(f"{v.budget} {v.arch} {v.variant}"
                     f"{' @' + str(v.threads) if v.threads else ''} {v.metric}{ref}: "
                     f"measured {_fmt(v.measured, v.unit)} > budget {_fmt(v.budget_value, v.unit)}"
                     f"{' (' + v.note + ')' if v.note else ''}")
    more = f" (+{len(bad) - 4} more)" if len(bad) > 4 else ""
    return f"{len(bad)} budget(s) broken: " + "; ".join(parts) + more


def missing_summary(verdicts: list[Verdict]) -> str:
    miss = [v for v in verdicts if v.verdict == MISSING]
    v = miss[0]
    return (f"{len(miss)} budget(s) could not be evaluated, first: {v.budget} {v.arch} {v.variant}"
            f"{' @' + str(v.threads) if v.threads else ''} {v.metric} has no measurement"
            f"{' (' + v.note + ')' if v.note else ''}")


# ---------------------------------------------------------------- measuring what a profile asks
def profile_rule(profile: Profile, quick: bool = False) -> tuple[str, StopRule, int]:
    m = profile.measure
    mode = "quick" if quick else m.get("mode", "default")
    rule, rounds = get_mode(mode)
    rule = rule.with_overrides(**{k: m.get(k) for k in ("warmup_runs", "warmup_s", "max_warmup_s", "min_runs",
                                                         "min_s", "max_s")})
    if not quick:
        rounds = m.get("rounds", rounds)
    return mode, rule, rounds


def measure_profile(profile: Profile, *, exports="exports", quick: bool = False, progress: bool = True,
                    pin: bool | None = None, spin: bool | None = None, rounds: int | None = None,
                    allow_code: bool = False):
    """Run what the profile asks through run_bench; returns ``(doc, remeasure)``."""
    from .bench.discover import discover_variants
    from .bench.runner import run_bench
    mode, rule, n_rounds = profile_rule(profile, quick)
    if rounds:
        n_rounds = rounds
    variants, skipped = discover_variants(exports, profile.preset, profile.archs, profile.runtimes,
                                          profile.precisions, allow_code=allow_code)
    variants = [v for v in variants if (v.runtime, v.precision) in profile.variants]
    m = profile.measure
    kw = dict(exports=exports, preset=profile.preset, archs=profile.archs, runtimes=profile.runtimes,
              precisions=profile.precisions, threads=profile.threads, batch=profile.batch, mode=mode, rule=rule,
              pin=m.get("pin", False) if pin is None else pin,
              spin=(m.get("spin", "on") == "on") if spin is None else spin, progress=progress,
              gemm_n=m.get("gemm_n", 1024), variants=variants, allow_code=allow_code)
    if "noisy_cv" in m:
        kw["noisy_cv"] = m["noisy_cv"]
    doc = run_bench(rounds=n_rounds, **kw)
    doc["settings"]["profile"] = profile.name
    if skipped:
        doc["skipped"] = skipped

    def remeasure(keys: set) -> dict:
        return run_bench(rounds=max(1, m.get("remeasure_rounds", 3)), select=keys, **kw)

    return doc, remeasure


def stale_records(doc: dict, exports="exports") -> list[str]:
    """One line per record whose sha256 is not the one the export under ``exports`` now lists for
    that variant (the export changed after the measurement). Records of exports that are not at
    hand are not judged here."""
    from pathlib import Path

    from .fileio import read_json_file
    out, manifests = [], {}
    for r in doc.get("results", []):
        key = (r.get("preset"), r.get("arch"))
        if key not in manifests:
            path = Path(exports) / str(key[0]) / str(key[1]) / "manifest.json"
            try:
                manifests[key] = read_json_file(path, "manifest") if path.is_file() else None
            except BadInput:
                manifests[key] = None
        m = manifests[key]
        if not isinstance(m, dict) or not r.get("sha256"):
            continue
        if r["runtime"] == "torch":
            now = (m.get("checkpoint") or {}).get("sha256")
        else:
            now = next((a.get("sha256") for a in m.get("artifacts", [])
                        if (a.get("runtime"), a.get("precision")) == (r["runtime"], r["precision"])), None)
        if now and now != r["sha256"]:
            out.append(f"{r['arch']} {r['runtime']}:{r['precision']} @{r['threads']} was timed on sha256 "
                       f"{r['sha256'][:12]}..., the export now holds {now[:12]}...")
    return out


def measure_accuracy(profile: Profile, doc: dict, exports="exports", *, log=None, allow_code: bool = False) -> dict:
    """For every (arch, variant) an accuracy budget of ``profile`` names on this host class,
    measure the retention through the deploy session on the export's held-out samples
    (:func:`drift_edge.heldout.measure_retention`; the fp32 reference and the samples once per
    export) and store it as ``retention_measured`` on the records of that variant. A variant
    whose export is not under ``exports`` is left unmeasured (its budget is then missing)."""
    from pathlib import Path

    from .heldout import _logits, heldout_samples, measure_retention
    from .hostinfo import host_class_of
    for r in doc.get("results", []):
        r.pop("retention_measured", None)
    cls = host_class_of(doc.get("host"))
    wanted: dict[str, list] = {}
    for b in profile.budgets:
        if b.kind == "accuracy" and b.holds_for(cls):
            for a in b.archs:
                wanted.setdefault(a, [])
                wanted[a] += [v for v in b.variants if v not in wanted[a]]
    for arch, variants in wanted.items():
        recs = {v: [r for r in doc.get("results", []) if (r["arch"], r["runtime"], r["precision"]) == (arch, *v)]
                for v in variants}
        path = Path(exports) / profile.preset / arch / "manifest.json"
        if not path.is_file() or not any(recs.values()):
            continue
        from .artifacts import open_export
        from .bench.worker import eager_classifier
        export = open_export(path)
        if export.manifest.get("weights") == "random-init":
            continue
        if log:
            log(f"measuring the held-out accuracy of {arch} ({', '.join(':'.join(v) for v in variants)}) through "
                "the deploy session")
        samples = heldout_samples(export.manifest)
        ref = _logits(eager_classifier(path, None), samples[0])
        for v, rs in recs.items():
            if not rs:
                continue
            m = measure_retention(path, *v, samples=samples, reference=ref, allow_code=allow_code,
                                  progress=log is not None)
            if log:
                log(f"  {arch} {':'.join(v)}: {len(samples[1])} held-out samples in {m['eval_seconds']:.1f} s "
                    f"({m['eval_ms_per_sample']:.2f} ms a sample)")
            for r in rs:
                r["retention_measured"] = m
    return doc


# ---------------------------------------------------------------- calibration
def calibrate(profile: Profile, doc: dict, margin: float) -> dict:
    """A new profile dict: the source profile with its absolute budgets replaced by measured
    values (median over rounds) times (1 + margin); relative and accuracy budgets kept."""
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and 0 <= margin < 10):
        raise BadInput(f"--margin must be in [0, 10), got {margin}")
    raw = {k: v for k, v in profile.raw.items() if k not in ("budgets", "calibration")}
    kept = [b for b in profile.raw.get("budgets", []) if b.get("kind") != "absolute"]
    host = doc.get("host", {})
    cpu = host.get("cpu_model", "?")
    today = _dt.date.today().isoformat()
    new = []
    for r in doc["results"]:
        if (r["runtime"], r["precision"]) not in profile.variants or r.get("p50_ms") is None:
            continue
        p50, p90 = round_metric(r, "p50"), round_metric(r, "p90")
        new.append({"kind": "absolute", "name": f"calibrated {r['arch']} {r['runtime']}:{r['precision']} @{r['threads']}",
                    "arch": r["arch"], "variant": f"{r['runtime']}:{r['precision']}", "threads": r["threads"],
                    "p50_ms": round(p50 * (1 + margin), 4), "p90_ms": round(p90 * (1 + margin), 4),
                    "source": "calibrated",
                    "note": f"measured p50 {p50:.4f} ms, p90 {p90:.4f} ms on {cpu}, {today}, margin {margin:g}"})
    raw["calibrate_on_device"] = False
    raw["calibration"] = {"date": today, "cpu_model": cpu, "margin": margin,
                          "cores_usable": host.get("cores_usable", host.get("cores_logical")),
                          "mode": doc.get("settings", {}).get("mode"), "rounds": doc.get("settings", {}).get("rounds"),
                          "note": "absolute budgets = measured median over rounds x (1 + margin)"}
    raw["budgets"] = kept + new
    return raw


def write_profile(raw: dict, out: Path, header: str = "") -> Path:
    import tomli_w

    from .fileio import atomic_write_text
    from .profiles import parse_profile
    parse_profile(raw, out)  # never write a profile that would not load
    text = tomli_w.dumps(_drop_none(raw))
    return atomic_write_text(out, header + text)


def _drop_none(obj):
    """TOML has no null: leave unset fields out."""
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj if v is not None]
    return obj
