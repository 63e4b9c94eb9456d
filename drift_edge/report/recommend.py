"""Which variant to deploy: the fastest one that meets a latency budget and an accuracy tolerance.

Pure logic on plain values (no files, no profiles), so it is testable on constructed cases; the
report feeds it candidates built from bench results and budgets read by ``drift_edge.profiles``.
The decision (:func:`decide`, a typed :class:`Decision`) is apart from its wording
(:func:`explain`); :func:`recommend` is both, as the report stores it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..console import fmt_ms
from ..errors import BadInput

LATENCY_ONLY_LABEL = "latency only: random-init weights, accuracy cannot be judged"
METRICS = ("p50_ms", "p90_ms")

#: :attr:`Decision.outcome` values
MEETS = "meets"                    # the fastest candidate that meets every target
MISSES_LATENCY = "misses-latency"  # none meets the latency targets within the tolerance: the fastest accurate one
MISSES_ACCURACY = "misses-accuracy"  # none within the tolerance meets latency: the least lossy fast one
MISSES_BOTH = "misses-both"        # nothing is accurate or fast enough: the smallest combined miss
NO_CANDIDATE = "no-candidate"      # every candidate failed or was not measured


@dataclass(frozen=True)
class Candidate:
    """One deployable choice: a variant at a thread count, with its measured latency and its
    accuracy change against the fp32 reference (a fraction: -0.02 is two points lost)."""
    name: str
    p50_ms: float
    accuracy_delta: float | None = None
    p90_ms: float | None = None
    status: str = "ok"
    arch: str | None = None
    runtime: str | None = None
    precision: str | None = None
    threads: int | None = None
    host: str | None = None
    breaches: tuple[str, ...] = ()  # the candidate's own profile budgets it breaks (e.g. a relative budget)
    preset: str | None = None
    drop_ci_pts: tuple[float, float] | None = None  # 95 % interval of the drop (points, positive = a loss)
    note: str | None = None         # why a candidate whose status is not ok is never recommended

    def latency(self, metric: str) -> float | None:
        return self.p90_ms if metric == "p90_ms" else self.p50_ms

    def drop_pts(self) -> float | None:
        return None if self.accuracy_delta is None else max(0.0, -100.0 * self.accuracy_delta)


@dataclass(frozen=True)
class Decision:
    """What :func:`decide` chose and why, as values: no wording."""
    outcome: str                            # MEETS, MISSES_LATENCY, MISSES_ACCURACY, MISSES_BOTH, NO_CANDIDATE
    choice: Candidate | None
    metric: str
    latency_budget_ms: float | None         # None: no absolute latency target
    tolerance_pts: float | None             # the tolerance judged (None: none, or accuracy unknown)
    latency_only: bool                      # accuracy unknown (random-init): judged on latency only
    considered: int                         # usable candidates
    excluded: tuple[str, ...] = ()          # "name (status)" of the candidates never eligible
    n_meeting: int = 0                      # how many candidates meet every target
    faster: tuple[Candidate, ...] = ()      # usable candidates faster than a meeting choice, fastest first
    excluded_faster: tuple[Candidate, ...] = ()  # never-eligible candidates faster than the choice, fastest first
    over_budget_ms: float | None = None     # how far the choice misses the latency budget
    over_tolerance_pts: float | None = None  # how far the choice misses the tolerance

    @property
    def meets(self) -> bool:
        return self.outcome == MEETS


@dataclass
class Recommendation:
    meets: bool
    choice: Candidate | None
    reason: str
    latency_budget_ms: float | None
    accuracy_tolerance_pts: float | None
    metric: str = "p50_ms"
    latency_only: bool = False
    over_budget_ms: float | None = None      # how far the closest choice misses the budget
    over_tolerance_pts: float | None = None  # how far the closest choice misses the tolerance
    considered: int = 0
    excluded: list[str] = field(default_factory=list)
    profile: str | None = None
    host: str | None = None
    scope: str | None = None
    speedup_vs_ort_fp32: float | None = None   # the choice's p50 against ONNX Runtime fp32 (same run, threads)
    speedup_vs_eager: float | None = None      # ... and against PyTorch eager fp32

    def to_dict(self) -> dict:
        d = asdict(self)
        d["choice"] = asdict(self.choice) if self.choice else None
        return d


def _pts(x: float) -> str:
    return f"{x:.2f} pts"


def _ms(x: float) -> str:
    return f"{fmt_ms(x)} ms"


def _check_targets(latency_budget_ms, accuracy_tolerance_pts, metric) -> None:
    if metric not in METRICS:
        raise BadInput(f"metric must be p50_ms or p90_ms, got {metric!r}")
    if latency_budget_ms is not None and not (isinstance(latency_budget_ms, (int, float)) and latency_budget_ms > 0):
        raise BadInput(f"latency budget must be a positive number of ms, got {latency_budget_ms!r}")
    if accuracy_tolerance_pts is not None and accuracy_tolerance_pts < 0:
        raise BadInput(f"accuracy tolerance must be >= 0 points, got {accuracy_tolerance_pts!r}")


def decide(candidates: list[Candidate], *, latency_budget_ms: float | None,
           accuracy_tolerance_pts: float | None = None, accuracy_known: bool = True,
           metric: str = "p50_ms") -> Decision:
    """The fastest candidate whose ``metric`` latency is within ``latency_budget_ms`` (``None``: no
    latency target), that breaks none of its own budgets (``Candidate.breaches``) and whose
    accuracy drop is at most ``accuracy_tolerance_pts`` points (``None``: no accuracy limit).

    Only candidates with status ``ok`` are ever chosen: ``inconclusive`` (a drop beyond the
    export's tolerance that its held-out set cannot establish), ``failed-tolerance``,
    ``failed-validation`` and ``failed`` are excluded (listed in ``excluded``, and those faster
    than the choice in ``excluded_faster``, so the wording can say why they were passed over).
    With ``accuracy_known`` false (random-init weights) accuracy is ignored (``latency_only``).
    When nothing meets every target, the choice is the closest candidate (``outcome`` says which
    target it misses) and ``over_budget_ms`` / ``over_tolerance_pts`` say by how much."""
    _check_targets(latency_budget_ms, accuracy_tolerance_pts, metric)
    budget = float("inf") if latency_budget_ms is None else float(latency_budget_ms)
    tol = None if (accuracy_tolerance_pts is None or not accuracy_known) else float(accuracy_tolerance_pts)
    out = [c for c in candidates if c.status != "ok"]
    excluded = tuple(f"{c.name} ({c.status})" for c in out)
    pool = [c for c in candidates if c.status == "ok" and isinstance(c.latency(metric), (int, float))]
    base = dict(metric=metric, latency_budget_ms=latency_budget_ms, tolerance_pts=tol,
                latency_only=not accuracy_known, considered=len(pool), excluded=excluded)
    timed_out = sorted((c for c in out if isinstance(c.latency(metric), (int, float))),
                       key=lambda c: (c.latency(metric), c.name))
    if not pool:
        return Decision(NO_CANDIDATE, None, excluded_faster=tuple(timed_out), **base)

    def passed_over(choice: Candidate) -> tuple:
        return tuple(c for c in timed_out if c.latency(metric) < choice.latency(metric))

    def acc_ok(c: Candidate) -> bool:
        d = c.drop_pts()
        return tol is None or (d is not None and d <= tol + 1e-9)

    def lat_ok(c: Candidate) -> bool:
        return c.latency(metric) <= budget and not c.breaches

    def speed(c: Candidate) -> tuple:
        return (c.latency(metric), c.p90_ms if c.p90_ms is not None else c.latency(metric), c.name)

    def over_budget(c: Candidate) -> float | None:
        return c.latency(metric) - budget if c.latency(metric) > budget else None

    def over_tol(c: Candidate) -> float | None:
        d = c.drop_pts()
        return None if d is None else d - tol

    meets = sorted((c for c in pool if acc_ok(c) and lat_ok(c)), key=speed)
    if meets:
        c = meets[0]
        faster = tuple(sorted((x for x in pool if speed(x) < speed(c)), key=speed))
        return Decision(MEETS, c, n_meeting=len(meets), faster=faster, excluded_faster=passed_over(c), **base)
    accurate = sorted((c for c in pool if acc_ok(c)), key=speed)
    if accurate:
        c = accurate[0]
        return Decision(MISSES_LATENCY, c, over_budget_ms=over_budget(c), excluded_faster=passed_over(c), **base)
    fast = [c for c in pool if lat_ok(c)]  # only reached with an accuracy tolerance (tol is not None)
    if fast:
        c = min(fast, key=lambda x: (x.drop_pts() if x.drop_pts() is not None else float("inf"), speed(x)))
        return Decision(MISSES_ACCURACY, c, over_tolerance_pts=over_tol(c), excluded_faster=passed_over(c), **base)

    def miss(x: Candidate) -> float:
        d = x.drop_pts()
        acc_miss = (d - tol) / max(tol, 0.1) if d is not None else float("inf")
        lat_miss = (x.latency(metric) - budget) / budget if latency_budget_ms is not None else 0.0
        return max(lat_miss, 0.0) + max(acc_miss, 0.0) + len(x.breaches)

    c = min(pool, key=lambda x: (miss(x), speed(x)))
    over = max(0.0, c.latency(metric) - budget) if latency_budget_ms is not None else None
    return Decision(MISSES_BOTH, c, over_budget_ms=over, over_tolerance_pts=over_tol(c),
                    excluded_faster=passed_over(c), **base)


def _signed_drop(c: Candidate) -> str:
    """The measured drop with its sign (the tolerance judges a gain as no drop, but the sentence
    beside its interval says what was measured): "0.20 pts", or "-0.64 pts (a gain)"."""
    d = -100.0 * c.accuracy_delta
    return f"{_pts(d)} (a gain)" if d < -0.005 else _pts(max(0.0, d))


def _ci(c: Candidate) -> str:
    return f" [{c.drop_ci_pts[0]:+.2f}, {c.drop_ci_pts[1]:+.2f}]" if c.drop_ci_pts else ""


def _passed_over(d: Decision) -> str:
    """"; not recommended although faster: X at 0.80 ms (inconclusive: ...)" for the excluded
    candidates faster than the choice (all excluded ones when there is no choice)."""
    xs = d.excluded_faster
    if not xs:
        return ""
    shown = "; ".join(f"{x.name} at {_ms(x.latency(d.metric))} ({x.note or x.status})" for x in xs[:3])
    more = f" (+{len(xs) - 3} more)" if len(xs) > 3 else ""
    head = "not recommended although faster" if d.choice is not None else "not recommended"
    return f"; {head}: {shown}{more}"


def explain(d: Decision) -> str:
    """One sentence for a :class:`Decision`: what was chosen, against which targets, by how much
    it meets or misses them, and which faster variants were passed over because their status is
    not ok (inconclusive, failed tolerance, failed validation...) and why."""
    c, tol, m = d.choice, d.tolerance_pts, d.metric
    has_budget = d.latency_budget_ms is not None
    budget = float(d.latency_budget_ms) if has_budget else float("inf")
    label = m.replace("_ms", "")
    suffix = _passed_over(d) + (f" [{LATENCY_ONLY_LABEL}]" if d.latency_only else "")
    if d.outcome == NO_CANDIDATE:
        return "no usable variant: every candidate failed or was not measured" + _passed_over(d)
    lat = c.latency(m)
    if d.outcome == MEETS:
        parts = [f"{c.name}: {label} {_ms(lat)} within the {_ms(budget)} budget ({_ms(budget - lat)} to spare)"
                 if has_budget else
                 f"{c.name}: {label} {_ms(lat)}, fastest that holds every budget of its own (no absolute latency target)"]
        if tol is not None:
            parts.append(f"accuracy drop {_signed_drop(c)}{_ci(c)} within the {_pts(tol)} tolerance")
        if d.faster:
            f = d.faster[0]
            parts.append(f"{len(d.faster)} faster variant(s) miss the accuracy tolerance (fastest: {f.name} "
                         f"at {_ms(f.latency(m))}, drop {_pts(f.drop_pts()) if f.drop_pts() is not None else 'unknown'})"
                         if tol is not None else f"{len(d.faster)} faster variant(s)")
        what = ("both" if has_budget else "the tolerance and their own budgets") if tol is not None \
            else ("the budget" if has_budget else "their own budgets")
        parts.append(f"fastest of {d.n_meeting} that meet {what}")
        return "; ".join(parts) + suffix
    target = f"the {_ms(budget)} {label} budget" if has_budget else "its latency budgets"
    if d.outcome == MISSES_LATENCY:
        reason = f"none meets {target}" + (" within the accuracy tolerance" if tol is not None else "")
        reason += f"; closest: {c.name} at {_ms(lat)}"
        if d.over_budget_ms is not None:
            reason += f", {_ms(d.over_budget_ms)} ({100 * d.over_budget_ms / budget:.0f} %) over budget"
        if c.breaches:
            reason += "; breaks " + "; ".join(c.breaches)
        return reason + suffix
    drop = c.drop_pts()
    if d.outcome == MISSES_ACCURACY:
        inside = f"the {_ms(budget)} budget" if has_budget else "its latency budgets"
        return (f"none stays within the {_pts(tol)} accuracy tolerance inside {inside}; "
                f"closest: {c.name} ({label} {_ms(lat)}) loses "
                + (f"{_pts(drop)}{_ci(c)}, {_pts(d.over_tolerance_pts)} beyond tolerance" if drop is not None
                   else "an unknown amount (no accuracy measured)")) + suffix
    return (f"none meets either {target} or the {_pts(tol)} tolerance; closest: {c.name} at {_ms(lat)}"
            + (f" ({_ms(d.over_budget_ms)} over budget)" if d.over_budget_ms else "")
            + (f", breaking {'; '.join(c.breaches)}" if c.breaches else "") + ", losing "
            + (f"{_pts(drop)}{_ci(c)} ({_pts(d.over_tolerance_pts)} beyond tolerance)" if drop is not None else
               "an unknown amount of accuracy")) + suffix


def recommend(candidates: list[Candidate], *, latency_budget_ms: float | None,
              accuracy_tolerance_pts: float | None = None,
              accuracy_known: bool = True, metric: str = "p50_ms") -> Recommendation:
    """:func:`decide`, worded by :func:`explain`, as the report stores it (the targets as given)."""
    d = decide(candidates, latency_budget_ms=latency_budget_ms, accuracy_tolerance_pts=accuracy_tolerance_pts,
               accuracy_known=accuracy_known, metric=metric)
    return Recommendation(d.meets, d.choice, explain(d), latency_budget_ms, accuracy_tolerance_pts, metric,
                          latency_only=d.latency_only, over_budget_ms=d.over_budget_ms,
                          over_tolerance_pts=d.over_tolerance_pts, considered=d.considered,
                          excluded=list(d.excluded))
