"""What a recommendation is made against: the latency budgets and accuracy tolerances of the
profiles (``drift-edge check``'s TOML), resolved per preset, architecture and host class, and
the breaches a measured host shows against them."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import BadInput


@dataclass(frozen=True)
class Constraint:
    """One latency budget (+ accuracy tolerance) of a profile, with the scope it applies to
    (``None`` fields: any)."""
    profile: str
    latency_budget_ms: float
    accuracy_tolerance_pts: float | None = None
    metric: str = "p50_ms"
    arch: str | None = None
    preset: str | None = None
    runtime: str | None = None
    precision: str | None = None
    threads: tuple[int, ...] | None = None
    batch: int | None = None

    def admits(self, runtime: str, precision: str) -> bool:
        return (not self.runtime or runtime == self.runtime) and (not self.precision or precision == self.precision)

    def scope_label(self) -> str:
        parts = [p for p in (self.arch, self.runtime, self.precision) if p]
        if self.threads:
            parts.append("threads " + ",".join(map(str, self.threads)))
        if self.batch and self.batch != 1:
            parts.append(f"batch {self.batch}")
        return " ".join(parts) or "any variant"

    @classmethod
    def from_dict(cls, d: dict) -> "Constraint":
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise BadInput(f"unknown constraint field(s): {', '.join(sorted(unknown))}")
        d = dict(d)
        d.setdefault("profile", "custom")
        if d.get("threads") is not None:
            d["threads"] = tuple(int(t) for t in d["threads"])
        return cls(**d)


def resolve_profiles(profiles, *, presets: list[str] | None = None) -> tuple[list[Constraint], list[str]]:
    """``profiles``: ``None``, a comma-separated string, or a list of profile names/paths (read by
    ``drift_edge.profiles``), :class:`Constraint` objects or constraint dicts. Returns the
    constraints and notes for the report (e.g. a profile whose preset differs from the results)."""
    if profiles is None:
        return [], []
    if isinstance(profiles, str):
        profiles = [p.strip() for p in profiles.split(",") if p.strip()]
    out, notes = [], []
    for p in profiles:
        if isinstance(p, Constraint):
            out.append(p)
        elif isinstance(p, dict):
            out.append(Constraint.from_dict(p))
        else:
            cs, ns = constraints_from_profile(str(p), presets=presets)
            out += cs
            notes += ns
    return out, notes


def constraints_from_profile(name: str, *, presets: list[str] | None = None) -> tuple[list[Constraint], list[str]]:
    """The deployment targets of one profile (a name under profiles/ or a TOML path), read with
    ``drift_edge.profiles.load_profile`` (its parser and validation; nothing is re-parsed here).

    One constraint per architecture of the profile. Latency target: the tightest absolute budget
    that applies to the arch (p50 where the profile gives one, else p90), whichever variant it was
    written for, since any variant that meets it meets the target; none: no target. Accuracy
    tolerance: the smallest ``max_drop_pts`` of its accuracy budgets (none: no limit). Candidates
    are the profile's variants and thread counts; each must also hold the profile's relative
    budgets that apply to it, judged by ``drift_edge.check.evaluate`` (see :func:`profile_breaches`)."""
    from ..profiles import load_profile

    prof = load_profile(name)
    if presets and prof.preset not in presets:
        return [], [f"profile {prof.name}: written for preset {prof.preset}, the results are "
                    f"{', '.join(presets)}; no recommendation made for it."]
    out = []
    for arch in prof.archs:
        absolute = [b for b in prof.budgets if b.kind == "absolute" and arch in b.archs]
        acc = [b.max_drop_pts for b in prof.budgets if b.kind == "accuracy" and arch in b.archs
               and b.max_drop_pts is not None]
        metric, budget, label = "p50_ms", None, ""
        p50 = [b for b in absolute if b.p50_ms is not None]
        if p50:
            pick = min(p50, key=lambda b: b.p50_ms)
            budget, label = pick.p50_ms, pick.label
        elif absolute:
            pick = min(absolute, key=lambda b: b.p90_ms)
            metric, budget, label = "p90_ms", pick.p90_ms, pick.label
        out.append(ProfileConstraint(profile=prof.name, latency_budget_ms=budget,
                                     accuracy_tolerance_pts=min(acc) if acc else None, metric=metric, arch=arch,
                                     preset=prof.preset, threads=tuple(prof.threads), batch=prof.batch,
                                     variants=tuple(prof.variants), budget_name=label, source=prof))
    notes = []
    if not any(b.kind == "absolute" for b in prof.budgets):
        notes.append(f"profile {prof.name} has no absolute latency budget (only relative ones): its "
                     "recommendation is the fastest variant that holds every relative budget applying to it.")
    return out, notes


@dataclass(frozen=True, eq=False)
class ProfileConstraint(Constraint):
    """A constraint derived from a ``drift_edge.profiles.Profile`` (kept in ``source``)."""
    variants: tuple = ()
    budget_name: str = ""
    source: object = None

    def admits(self, runtime: str, precision: str) -> bool:
        return not self.variants or (runtime, precision) in self.variants

    def scope_label(self) -> str:
        return super().scope_label() + (f" (target: budget {self.budget_name})" if self.budget_name else "")


def host_class_warnings(constraints, hosts: dict) -> list[str]:
    """One warning per profile whose target host class (``host_class``) differs from the class of
    a host that measured the results: its budgets describe another kind of CPU."""
    from ..hostinfo import host_class_of
    out, seen = [], set()
    for prof in (getattr(c, "source", None) for c in constraints):
        target = getattr(prof, "host_class", None)
        if not target or id(prof) in seen:
            continue
        seen.add(id(prof))
        other = sorted(k for k, h in hosts.items() if host_class_of(h) != target)   # a key names its class
        if other:
            out.append(f"profile {prof.name} targets host class {target}, but these results were measured on "
                       f"{', '.join(other)}: its budgets and recommendation describe another CPU class")
    return out


def profile_breaches(profile, host_doc: dict) -> dict[tuple, list[str]]:
    """``{(arch, runtime, precision, threads): ["budget: measured > limit", ...]}`` for the
    relative budgets of ``profile`` that fail on one host's results (``drift_edge.check.evaluate``)."""
    from ..check import FAIL, evaluate

    out: dict[tuple, list[str]] = {}
    for v in evaluate(profile, host_doc):
        if v.kind != "relative" or v.verdict != FAIL or v.measured is None:
            continue
        out.setdefault((v.arch, *v.runtime_precision, v.threads), []).append(
            f"{v.budget} {v.measured:.2f}x > {v.budget_value:.2f}x (vs {v.reference})")
    return out
