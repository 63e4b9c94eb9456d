"""What check prints: the verdict table, and one line each on what failed, what could not be
evaluated, what is inconclusive and what the host class means for the budgets."""
from __future__ import annotations

from ..console import fmt_ms
from ..mdtable import one_line
from ..profiles import Profile
from ..records import Verdict
from .verdicts import FAIL, INCONCLUSIVE, MISSING, NO_BUDGET

def _fmt(v, unit):
    if v is None:
        return "-"
    if unit == "share":
        return f"{100 * v:.1f} %"
    if unit == "convs":
        return f"{v:.0f}"
    return f"{fmt_ms(v)} ms" if unit == "ms" else f"{v:.3f}x" if unit == "x" else f"{v:.2f} pts"


def format_verdicts(verdicts: list[Verdict]) -> str:
    """The verdict table, then one line per accuracy verdict that needs its reason: inconclusive
    (the interval, McNemar p, the samples that would decide) or FAIL."""
    from ..console import verdict_table
    lines = [verdict_table(verdicts, _fmt)]
    for v in verdicts:
        if v.kind == "accuracy" and v.note and v.verdict in (INCONCLUSIVE, FAIL):
            lines.append(one_line(f"{v.verdict}: {v.budget} {v.arch} {v.variant}: {v.note}"))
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
    from ..hostinfo import HOST_CLASS_INFO, host_class_of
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
