"""How the report words accuracy retention (drift_edge.retention, carried in every bf16/int8
artifact record as ``retention``): each accuracy with its 95 % Wilson interval, the drop with its
paired interval and exact McNemar p, top-1 agreement, KL and logit cosine, and the verdict
(ok / inconclusive with the sample count that would decide / failed tolerance).

On random-init weights the labels mean nothing: only agreement, KL and cosine are shown, and
they are labelled as such (:data:`RANDOM_LABEL`).
"""
from __future__ import annotations

from ..check import paired_counts

REDUCED = ("bf16", "int8-dynamic", "int8-static")
RANDOM_LABEL = "random-init: agreement with fp32 only, accuracy not meaningful"
VERDICT_LABEL = {"ok": "ok", "inconclusive": "inconclusive", "failed-tolerance": "failed tolerance"}


def is_random(v) -> bool:
    return getattr(v, "weights", None) == "random-init"


def judged(v) -> bool:
    """The variant's retention carries the paired table (trained weights, a reduced precision)."""
    return not is_random(v) and paired_counts(v.retention) is not None


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def fmt_pct_ci(x, ci) -> str:
    """``97.12 % [96.40, 97.71]`` (fractions in, percent out)."""
    if not _num(x):
        return "—"
    s = f"{100 * x:.2f} %"
    if isinstance(ci, (list, tuple)) and len(ci) == 2 and all(_num(c) for c in ci):
        s += f" [{100 * ci[0]:.2f}, {100 * ci[1]:.2f}]"
    return s


def drop_pts(v) -> float | None:
    """The accuracy drop against fp32 in points (positive = a loss): from the paired table where
    there is one, else from the point ``accuracy_delta``."""
    ret = v.retention or {}
    if judged(v) and _num(ret.get("drop_pts")):
        return float(ret["drop_pts"])
    if judged(v):
        n11, b, c, n00 = paired_counts(ret)
        return 100.0 * (b - c) / (n11 + b + c + n00)
    if _num(v.accuracy_delta) and not is_random(v):
        return -100.0 * float(v.accuracy_delta)
    return None


def drop_ci(v) -> tuple[float, float] | None:
    ci = (v.retention or {}).get("drop_ci_pts") if judged(v) else None
    if isinstance(ci, (list, tuple)) and len(ci) == 2 and all(_num(c) for c in ci):
        return float(ci[0]), float(ci[1])
    return None


def fmt_drop(v, *, with_p: bool = False) -> str:
    """``+0.40 pts [-0.12, +0.95]`` (positive = a loss), ``, McNemar p=0.21`` with ``with_p``."""
    d = drop_pts(v)
    if d is None:
        return "—"
    s = f"{d:+.2f} pts"
    ci = drop_ci(v)
    if ci:
        s += f" [{ci[0]:+.2f}, {ci[1]:+.2f}]"
    p = (v.retention or {}).get("mcnemar_p")
    if with_p and judged(v) and _num(p):
        s += f", McNemar p{'' if p < 0.001 else '='}{fmt_p(p)}"
    return s


def fmt_p(p) -> str:
    if not _num(p):
        return "—"
    return "<0.001" if p < 0.001 else f"{p:.3g}"


def fmt_kl(x) -> str:
    return "—" if not _num(x) else ("0" if x == 0 else f"{x:.2e}")


def fmt_cos(x) -> str:
    return "—" if not _num(x) else f"{x:.5f}"


def verdict(v) -> str | None:
    """``ok`` / ``inconclusive`` / ``failed-tolerance`` of a reduced-precision variant on trained
    weights (the status the export gave, which the recommendation obeys; else the retention's own
    verdict), None where nothing was judged."""
    if is_random(v) or v.precision not in REDUCED:
        return None
    if v.status in ("inconclusive", "failed-tolerance"):
        return v.status
    ver = (v.retention or {}).get("verdict")
    if ver in VERDICT_LABEL:
        return ver
    return "ok" if v.status == "ok" and judged(v) and (v.retention or {}).get("tolerance_pts") is not None else None


def n_to_decide(v) -> int | None:
    nd = (v.retention or {}).get("n_to_decide")
    return nd if isinstance(nd, int) and not isinstance(nd, bool) else None


def verdict_label(v) -> str:
    """The verdict as a table shows it; an inconclusive one says how many samples would decide."""
    if is_random(v):
        return "n/a (random-init)"
    ver = verdict(v)
    if ver is None:
        return "—" if v.precision not in REDUCED else "not judged"
    tol = (v.retention or {}).get("tolerance_pts")
    at = f" at {tol:g} pts" if _num(tol) else ""
    if ver == "inconclusive":
        nd = n_to_decide(v)
        return f"inconclusive{at}" + (f" (n ≈ {nd:,} would decide)" if nd else " (no practical n decides)")
    return VERDICT_LABEL[ver] + at


def kept(v) -> str:
    """What a variant keeps of the fp32 model, in one cell: the drop with its interval, the
    verdict and the agreement (trained); agreement and KL, labelled, on random-init weights."""
    if getattr(v, "reference", False):
        return "reference"
    ret = v.retention or {}
    agr = ret.get("top1_agreement", v.top1_agreement)
    if is_random(v):
        parts = ["n/a (random)"]
        if _num(agr):
            parts.append(f"agr. {100 * agr:.1f} %")
        if _num(ret.get("kl_mean")):
            parts.append(f"KL {fmt_kl(ret['kl_mean'])}")
        return ", ".join(parts)
    parts = [f"drop {fmt_drop(v)}" if drop_pts(v) is not None else "accuracy not measured"]
    ver = verdict(v)
    if ver is not None:
        parts.append(verdict_label(v))
    if _num(agr):
        parts.append(f"agr. {100 * agr:.1f} %")
    return ", ".join(parts)


def why_not(v) -> str:
    """Why a variant whose status is not ok is never recommended, in a few words."""
    ret = v.retention or {}
    if v.status == "inconclusive":
        nd = n_to_decide(v)
        tol = ret.get("tolerance_pts")
        return (f"inconclusive: drop {fmt_drop(v, with_p=True)} — beyond the {tol:g} pts tolerance but not "
                f"significantly" if _num(tol) else f"inconclusive: drop {fmt_drop(v, with_p=True)}") + \
            (f"; n ≈ {nd:,} would decide" if nd else "")
    if v.status == "failed-tolerance":
        tol = ret.get("tolerance_pts")
        return (f"failed tolerance: drop {fmt_drop(v, with_p=True)}"
                + (f" — significantly beyond {tol:g} pts" if _num(tol) else ""))
    err = str(v.error).splitlines()[0][:100] if v.error else ""
    return v.status.replace("-", " ") + (f": {err}" if err else "")
