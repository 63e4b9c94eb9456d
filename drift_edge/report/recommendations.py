"""From measured variants and a profile's constraints to the report's recommendations: the
candidates of each host and constraint, the decision (drift_edge.report.recommend), and how the
report shows them (the table and the summary bullet)."""
from __future__ import annotations

from .constraints import Constraint, ProfileConstraint, profile_breaches
from .document import Table
from .formatting import fmt_ms, fmt_pts, fmt_x
from .merge import variant_label
from .recommend import Candidate, Recommendation, recommend
from .variants import MeasuredVariant, index, p50_at, p50_of
from . import accuracy as acc

def candidates_for(variants: list[MeasuredVariant], host: str, c: Constraint,
                   breaches: dict[tuple, list[str]] | None = None) -> list[Candidate]:
    """Every (variant, thread count) measured on ``host`` that the constraint's scope admits,
    with the budgets of its own that it breaks (``breaches``, keyed arch, runtime, precision, threads).

    A variant whose status is not ok (inconclusive, failed tolerance, failed validation...) is a
    candidate too, with ``note`` saying why: :func:`~.recommend.decide` never picks it, and the
    wording names it where it is faster than the choice. Oversubscribed thread counts (more
    threads than the host has) are measured but never candidates."""
    breaches = breaches or {}
    out = []
    for v in variants:
        if v.host != host or (c.arch and v.arch != c.arch) or (c.preset and v.preset != c.preset):
            continue
        if not c.admits(v.runtime, v.precision):
            continue
        for t, r in sorted(v.by_threads.items()):
            if c.threads and t not in c.threads:
                continue
            if c.batch and int(r.get("batch", 1) or 1) != c.batch:
                continue
            if p50_of(r, ok_only=False) is None:
                continue
            if r.get("oversubscribed"):   # more threads than the host has: measured, never recommended
                continue
            if v.latency_note:            # measured off its target CPU (ExecuTorch on x86): never ranked
                continue
            status = v.status if v.status != "ok" else r.get("status", "ok")
            ci = acc.drop_ci(v)
            out.append(Candidate(name=f"{v.arch} {variant_label(v.runtime, v.precision)} @{t}t",
                                 p50_ms=float(r["p50_ms"]), p90_ms=r.get("p90_ms"),
                                 accuracy_delta=v.accuracy_delta, status=status, arch=v.arch,
                                 runtime=v.runtime, precision=v.precision, threads=t, host=host,
                                 breaches=tuple(breaches.get((v.arch, v.runtime, v.precision, t), ())),
                                 preset=v.preset, drop_ci_pts=ci,
                                 note=None if status == "ok" else acc.why_not(v)))
    return out


def make_recommendations(variants: list[MeasuredVariant], merged: dict, constraints: list[Constraint],
                         *, random_init) -> list[Recommendation]:
    """One recommendation per constraint and host. ``random_init``: the ``preset/arch`` keys with
    untrained weights (a bool applies to all): a constraint whose candidates include one is judged
    on latency only. Each recommendation carries its choice's speed-up over ONNX Runtime fp32
    and PyTorch eager fp32 (same host, run and thread count)."""
    recs = []
    cache: dict[tuple, dict] = {}
    idx = index(variants)
    for c in constraints:
        for h in merged["hosts"]:
            br = {}
            if isinstance(c, ProfileConstraint) and c.source is not None:
                key = (id(c.source), h)
                if key not in cache:
                    doc = {"host": merged["hosts"][h], "results": [r for r in merged["results"] if r["host"] == h]}
                    cache[key] = profile_breaches(c.source, doc)
                br = cache[key]
            cands = candidates_for(variants, h, c, br)
            if isinstance(random_init, bool):
                unknown = random_init
            else:
                unknown = any(f"{x.preset}/{x.arch}" in random_init for x in cands)
            rec = recommend(cands, latency_budget_ms=c.latency_budget_ms,
                            accuracy_tolerance_pts=c.accuracy_tolerance_pts, accuracy_known=not unknown,
                            metric=c.metric)
            rec.profile, rec.host, rec.scope = c.profile, h, c.scope_label()
            ch = rec.choice
            if ch is not None:
                for attr, rt in (("speedup_vs_ort_fp32", "onnxruntime"), ("speedup_vs_eager", "torch")):
                    ref = p50_at(idx, h, ch.preset, ch.arch, rt, "fp32", ch.threads)
                    setattr(rec, attr, ref / ch.p50_ms if ref and ch.p50_ms else None)
            recs.append(rec)
    return recs


def _choice_kept(r: Recommendation, variants_idx: dict) -> str:
    ch = r.choice
    if ch is None:
        return "—"
    if r.latency_only:
        return "n/a (random-init)"
    v = variants_idx.get((ch.host, ch.preset, ch.arch, ch.runtime, ch.precision))
    return acc.kept(v) if v is not None else fmt_pts(ch.accuracy_delta)


def recommendation_table(recs: list[Recommendation], variants: list[MeasuredVariant] | None = None) -> Table:
    idx = index(variants or [])
    rows, classes = [], []
    for r in recs:
        ch = r.choice
        verdict = "meets" if r.meets else ("closest (misses)" if ch else "none")
        if r.latency_only:
            verdict += " [latency only]"
        tol = "ignored (random-init)" if r.latency_only else (
            "none" if r.accuracy_tolerance_pts is None else f"{r.accuracy_tolerance_pts:.2f} pts")
        lat = (f"{r.metric[:3]} ≤ {fmt_ms(r.latency_budget_ms)} ms" if r.latency_budget_ms is not None
               else "relative budgets only")
        rows.append([r.profile or "?", r.host or "?", r.scope or "any", lat,
                     tol, ch.name if ch else "—", fmt_ms(ch.latency(r.metric)) if ch else "—",
                     fmt_x(r.speedup_vs_ort_fp32), fmt_x(r.speedup_vs_eager), _choice_kept(r, idx),
                     verdict, _gap(r), str(len(r.excluded)) if r.excluded else "—"])
        classes.append("meets" if r.meets else "misses")
    return Table("Recommended variant per profile and host",
                 ["profile", "host", "scope", "latency budget", "accuracy tolerance", "recommended", "latency (ms)",
                  "vs ONNX Runtime fp32", "vs PyTorch eager", "accuracy kept (drop [95 % CI])", "verdict",
                  "missed by", "not eligible (status not ok)"], rows, classes,
                 "The fastest (variant, thread count) with status ok meeting both the latency budget and the accuracy "
                 "tolerance; where none does, the closest and by how much. Speed-ups: p50 ratios in the same run at "
                 "the same thread count. Inconclusive and failed variants are never recommended: the reasons above "
                 "name the faster ones passed over and why.")


def _gap(r: Recommendation) -> str:
    parts = []
    if r.over_budget_ms is not None and r.over_budget_ms > 0 and r.latency_budget_ms:
        parts.append(f"+{fmt_ms(r.over_budget_ms)} ms ({100 * r.over_budget_ms / r.latency_budget_ms:.0f} %)")
    if r.over_tolerance_pts is not None and r.over_tolerance_pts > 0:
        parts.append(f"+{r.over_tolerance_pts:.2f} pts")
    if r.choice and r.choice.breaches and not r.meets:
        parts.append(f"breaks {len(r.choice.breaches)} relative budget(s)")
    return ", ".join(parts) or ("—" if r.meets else "?")


def recommendation_bullet(r: Recommendation, idx: dict) -> str:
    head = f"{r.profile}" + (f" ({r.scope})" if r.scope else "") + f" on {r.host}"
    out = f"{head}: {'USE' if r.meets else 'NONE MEETS'} — {r.reason}"
    ch = r.choice
    if ch is not None:
        sp = [f"{fmt_x(x)} {what}" for x, what in ((r.speedup_vs_ort_fp32, "ONNX Runtime fp32"),
                                                  (r.speedup_vs_eager, "PyTorch eager fp32")) if x]
        if sp:
            out += f". Speed: {' and '.join(sp)} (p50 ratios, same run, {ch.threads} thread(s))"
        out += f". Keeps: {_choice_kept(r, idx)}"
    return out
