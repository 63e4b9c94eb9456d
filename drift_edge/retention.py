"""Accuracy retention of a reduced-precision variant against its fp32 reference, with its
uncertainty (stdlib only: ``math`` and ``statistics``; no scipy).

Both models are run on the *same* held-out samples, so the comparison is paired. Per sample
each model is right or wrong, which gives the 2x2 table

=================  ===============  ===============
                   variant right    variant wrong
=================  ===============  ===============
fp32 right         ``n11``          ``b``
fp32 wrong         ``c``            ``n00``
=================  ===============  ===============

and the accuracy drop ``D = acc_fp32 - acc_variant = (b - c) / n`` (positive = the variant is
worse). What is reported:

- each accuracy with a Wilson score interval;
- the exact two-sided McNemar test of "no change" (``b`` ~ Binomial(b + c, 1/2) given the
  discordant count), ``p = min(1, 2 * P(X <= min(b, c)))``;
- a confidence interval of the paired difference ``D`` (Newcombe 1998, method 10: Wilson
  intervals of both accuracies combined with the correlation of the pairs, the "square and
  add" hybrid score interval; its ``phi`` carries Newcombe's continuity correction);
- top-1 agreement, mean ``KL(p_fp32 || p_variant)`` of the softmax outputs, mean cosine of the
  logit vectors.

Tolerance verdict for a tolerance ``tau`` (largest acceptable drop, a fraction; reported in
points = percent) at level ``alpha`` (0.05):

- ``"ok"``: the observed drop is within tolerance, ``D <= tau``;
- ``"failed-tolerance"``: the drop is beyond tolerance *and* that is established by the data:
  ``D > tau`` and the lower end of the ``1 - alpha`` interval of ``D`` is above ``tau`` (the
  drop is significantly larger than the tolerance, a one-sided test at ``alpha / 2``) *and*
  the exact McNemar test rejects "no change" (``p < alpha``). Requiring both keeps the verdict
  consistent with the exact test where the asymptotic interval and the exact test disagree
  (small discordant counts), and for ``tau = 0`` it reads "significantly worse";
- ``"inconclusive"``: otherwise (beyond tolerance, but not significantly so). ``n_to_decide``
  then gives the number of samples at which the *observed* cell proportions would make the
  verdict ``failed-tolerance`` (the table scaled to ``n'`` samples and rounded), i.e. how large
  a held-out set would settle it if the drop is real.

``equivalent`` says the stronger statement that the upper end of the interval of ``D`` is within
tolerance (the data show the drop is at most ``tau``), whatever the verdict.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from statistics import NormalDist

import numpy as np

from .errors import BadInput
from .metrics import logit_cosine, macro_f1
from .records import is_finite_number, is_int

EXACT_MAX = 20000          # exact integer binomial sums up to this many discordant pairs
N_DECIDE_MAX = 10 ** 9     # n_to_decide beyond this is reported as None


def z_value(confidence: float = 0.95) -> float:
    if not 0.0 < confidence < 1.0:
        raise BadInput(f"confidence must be in (0, 1), got {confidence}")
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(k: float, n: float, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``k`` may be fractional for
    scaled tables). ``n = 0`` gives ``(0, 1)``."""
    if n < 0 or k < 0 or k > n:
        raise BadInput(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    z = z_value(confidence)
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def binom_half_cdf(k: int, n: int) -> float:
    """``P(X <= k)`` for ``X ~ Binomial(n, 1/2)``: exact (integer arithmetic) for
    ``n <= EXACT_MAX``, else summed in log space from ``k`` downwards until the terms vanish."""
    if n < 0:
        raise BadInput(f"n must be >= 0, got {n}")
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if n <= EXACT_MAX:
        return sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    log_half_n = -n * math.log(2.0)
    lg_n1 = math.lgamma(n + 1)
    top = lg_n1 - math.lgamma(k + 1) - math.lgamma(n - k + 1) + log_half_n
    total, term, i = 0.0, 1.0, k
    while i >= 0:                                   # terms relative to the one at k
        total += term
        if term < 1e-17 * total:
            break
        term *= i / (n - i + 1)                     # pmf(i - 1) / pmf(i)
        i -= 1
    return min(1.0, math.exp(top + math.log(total)))


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value for discordant counts ``b`` and ``c``."""
    b, c = int(b), int(c)
    if b < 0 or c < 0:
        raise BadInput(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return min(1.0, 2.0 * binom_half_cdf(min(b, c), b + c))


def paired_difference_ci(n11: float, b: float, c: float, n00: float,
                         confidence: float = 0.95) -> tuple[float, float]:
    """Interval of ``(b - c) / n`` = accuracy of the reference minus that of the variant
    (Newcombe 1998, method 10). Cells as in the module docstring."""
    cells = (n11, b, c, n00)
    if any(v < 0 for v in cells):
        raise BadInput(f"table cells must be >= 0, got {cells}")
    n = float(sum(cells))
    if n == 0:
        return -1.0, 1.0
    r1, r2 = n11 + b, n11 + c                      # reference right, variant right
    p1, p2 = r1 / n, r2 / n
    l1, u1 = wilson_interval(r1, n, confidence)
    l2, u2 = wilson_interval(r2, n, confidence)
    denom = r1 * (n - r1) * r2 * (n - r2)
    phi = 0.0
    if denom > 0:
        a = n11 * n00 - b * c
        corr = a - n / 2 if a > n / 2 else (a if a < 0 else 0.0)
        phi = corr / math.sqrt(denom)
    d = p1 - p2
    lo = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2, 0.0))
    hi = d + math.sqrt(max((p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2, 0.0))
    return max(-1.0, lo), min(1.0, hi)


def _log_softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(1, keepdims=True)
    return z - np.log(np.exp(z).sum(1, keepdims=True))


def kl_from_logits(ref_logits, logits) -> np.ndarray:
    """Per-sample ``KL(softmax(ref) || softmax(variant))`` in nats."""
    a, b = np.asarray(ref_logits, np.float64), np.asarray(logits, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise BadInput(f"logits must be two [N, C] arrays of one shape, got {a.shape} and {b.shape}")
    la, lb = _log_softmax(a), _log_softmax(b)
    return np.maximum((np.exp(la) * (la - lb)).sum(1), 0.0)


def within_tolerance(drop: float, tolerance: float) -> bool:
    """THE tolerance rule, for every runtime's verdict and accuracy-aware fallback: an accuracy
    drop (a fraction, positive = worse) at most ``tolerance`` (a fraction)."""
    return drop <= tolerance + 1e-12


def verdict(n11, b, c, n00, tolerance: float, alpha: float = 0.05) -> str:
    """``"ok"``, ``"failed-tolerance"`` or ``"inconclusive"`` (module docstring) for a drop
    tolerance given as a fraction (0.01 = 1 point)."""
    n = n11 + b + c + n00
    if n <= 0:
        raise BadInput("a verdict needs at least one sample")
    if within_tolerance((b - c) / n, tolerance):
        return "ok"
    lo, _ = paired_difference_ci(n11, b, c, n00, 1.0 - alpha)
    if lo > tolerance and mcnemar_exact(round(b), round(c)) < alpha:
        return "failed-tolerance"
    return "inconclusive"


def n_to_decide(n11, b, c, n00, tolerance: float, alpha: float = 0.05) -> int | None:
    """Smallest sample count ``n' >= n`` at which the observed cell proportions (the table
    scaled to ``n'`` and rounded) would give ``failed-tolerance``; ``None`` where the observed
    drop is within tolerance (nothing to decide) or the answer exceeds ``N_DECIDE_MAX``."""
    n = n11 + b + c + n00
    if n <= 0 or within_tolerance((b - c) / n, tolerance):
        return None

    def fails(m: int) -> bool:
        s = m / n
        cells = [round(v * s) for v in (n11, b, c, n00)]
        if sum(cells) == 0:
            return False
        return verdict(*cells, tolerance=tolerance, alpha=alpha) == "failed-tolerance"

    if fails(n):
        return n
    lo, hi = n, 2 * n
    while not fails(hi):
        lo, hi = hi, hi * 2
        if hi > N_DECIDE_MAX:
            return None
    while hi - lo > max(1, lo // 1000):            # 0.1 % resolution is plenty for a sample count
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if fails(mid) else (mid, hi)
    return hi


#: what :func:`verdict` can say
VERDICTS = ("ok", "inconclusive", "failed-tolerance")


@dataclass(frozen=True)
class Judgement:
    """A paired table judged against a tolerance in points: the drop, its interval, the exact
    McNemar p, the verdict, the samples that would decide an inconclusive one, and how all of it
    is said. The one place a check budget, the int8 ladder and an export's record word it."""
    n: int
    b: int
    c: int
    drop_pts: float
    drop_ci_pts: tuple[float, float]
    mcnemar_p: float
    tolerance_pts: float
    verdict: str
    n_to_decide: int | None

    @classmethod
    def of_table(cls, n11: int, b: int, c: int, n00: int, tolerance_pts: float, confidence: float = 0.95):
        """Judge the paired table ``(n11, b, c, n00)`` at ``tolerance_pts`` (:func:`verdict`)."""
        n = n11 + b + c + n00
        tol, alpha = float(tolerance_pts) / 100.0, 1.0 - confidence
        lo, hi = paired_difference_ci(n11, b, c, n00, confidence)
        v = verdict(n11, b, c, n00, tol, alpha)
        return cls(n=n, b=b, c=c, drop_pts=100.0 * (b - c) / n, drop_ci_pts=(100.0 * lo, 100.0 * hi),
                   mcnemar_p=mcnemar_exact(b, c), tolerance_pts=float(tolerance_pts), verdict=v,
                   n_to_decide=n_to_decide(n11, b, c, n00, tol, alpha) if v == "inconclusive" else None)

    @classmethod
    def of_stats(cls, stats: dict, tolerance_pts: float):
        """The judgement a :meth:`Retention.to_dict` already holds (nothing recomputed)."""
        lo, hi = stats["drop_ci_pts"]
        return cls(n=stats["n"], b=stats["b"], c=stats["c"], drop_pts=stats["drop_pts"], drop_ci_pts=(lo, hi),
                   mcnemar_p=stats["mcnemar_p"], tolerance_pts=float(tolerance_pts), verdict=stats["verdict"],
                   n_to_decide=stats.get("n_to_decide"))

    def evidence(self) -> str:
        """``drop 2.17 pts, 95 % interval [-0.82, 5.16], McNemar p=0.219 (n=200, b=5, c=1)``."""
        lo, hi = self.drop_ci_pts
        return (f"drop {self.drop_pts:.2f} pts, 95 % interval [{lo:.2f}, {hi:.2f}], McNemar p={self.mcnemar_p:.3g} "
                f"(n={self.n}, b={self.b}, c={self.c})")

    def explain(self, against: str = "tolerance", suffix: str = "", inconclusive_means: str = "") -> str | None:
        """Why the verdict is not ``ok`` (None where it is): ``against`` names what the tolerance
        is (``tolerance``, ``budget``), ``suffix`` follows the evidence, ``inconclusive_means``
        what an inconclusive verdict leads to (``, so it does not fail the check``)."""
        if self.verdict == "ok":
            return None
        what = f"{self.evidence()}{suffix}"
        if self.verdict == "failed-tolerance":
            return f"{what}: significantly beyond the {self.tolerance_pts:g} pts {against}"
        return (f"{what}: beyond the {self.tolerance_pts:g} pts {against} but not significantly{inconclusive_means}; "
                + (f"about {self.n_to_decide} held-out samples would decide if the drop is real" if self.n_to_decide
                   else "no practical sample count would decide it"))


#: retention fields a verdict is computed from: the paired table (non-negative integers) and the
#: figures shown beside it (finite numbers; fractions <= 1 where marked)
_RET_INT = ("n", "both_right", "b", "c", "both_wrong", "n_to_decide")
_RET_NUM = ("accuracy", "reference_accuracy", "accuracy_delta", "drop", "drop_pts", "mcnemar_p",
            "top1_agreement", "kl_mean", "logit_cosine", "tolerance_pts")
_RET_SIGNED = ("drop", "drop_pts", "logit_cosine", "accuracy_delta")
_RET_FRACTION = ("accuracy", "reference_accuracy", "mcnemar_p", "top1_agreement")
_RET_PAIRS = ("accuracy_ci", "reference_accuracy_ci", "drop_ci", "drop_ci_pts")


def document_problems(ret, at: str, *, required: tuple[str, ...] = ()) -> list[str]:
    """Problems with a retention read back from a file (what :meth:`Retention.to_dict` writes),
    named ``at``: an object or null; where its fields are present they have their types, its
    fractions lie in 0..1, its intervals are ``[low, high]`` and its paired table sums to ``n``.
    ``required``: fields that must be there (not null), so that null itself is refused too."""
    if ret is None:
        return [f"{at} must be an object (what Retention.to_dict() writes)"] if required else []
    if not isinstance(ret, dict):
        return [f"{at} must be an object or null, got {ret!r}"]
    errs = [f"{at}.{k} missing" for k in required if ret.get(k) is None]
    for k in _RET_INT:
        if ret.get(k) is not None and not (is_int(ret[k]) and ret[k] >= 0):
            errs.append(f"{at}.{k} must be a non-negative integer or null, got {ret[k]!r}")
    for k in _RET_NUM:
        v = ret.get(k)
        if v is None:
            continue
        if not is_finite_number(v) or (k not in _RET_SIGNED and v < 0):
            errs.append(f"{at}.{k} must be a finite{'' if k in _RET_SIGNED else ' non-negative'} number or null, "
                        f"got {v!r}")
        elif k in _RET_FRACTION and v > 1:
            errs.append(f"{at}.{k} is a fraction (0..1), got {v!r}")
    for k in _RET_PAIRS:
        v = ret.get(k)
        if v is not None and not (isinstance(v, list) and len(v) == 2 and all(is_finite_number(x) for x in v) and v[0] <= v[1]):
            errs.append(f"{at}.{k} must be [low, high] (finite, low <= high) or null, got {v!r}")
    if ret.get("verdict") is not None and ret["verdict"] not in VERDICTS:
        errs.append(f"{at}.verdict {ret['verdict']!r} not one of {', '.join(VERDICTS)} or null")
    cells = [ret.get(k) for k in ("both_right", "b", "c", "both_wrong")]
    if all(is_int(x) and x >= 0 for x in cells) and is_int(ret.get("n")) and sum(cells) != ret["n"]:
        errs.append(f"{at}: both_right + b + c + both_wrong = {sum(cells)} != n = {ret['n']}")
    return errs


@dataclass
class Retention:
    """A variant against its fp32 reference on the same ``n`` samples (module docstring).
    Accuracies and the drop are fractions; ``*_pts`` fields are in points (percent)."""
    n: int
    accuracy: float
    accuracy_ci: tuple[float, float]
    reference_accuracy: float
    reference_accuracy_ci: tuple[float, float]
    accuracy_delta: float                  # variant minus reference (negative = a drop)
    drop: float                            # reference minus variant
    drop_ci: tuple[float, float]
    both_right: int
    b: int                                 # reference right, variant wrong
    c: int                                 # reference wrong, variant right
    both_wrong: int
    mcnemar_p: float
    top1_agreement: float
    kl_mean: float
    logit_cosine: float
    f1: float | None
    confidence: float
    tolerance_pts: float | None
    verdict: str | None
    equivalent: bool | None                # drop_ci upper end within tolerance
    n_to_decide: int | None                # only for an inconclusive verdict

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("accuracy_ci", "reference_accuracy_ci", "drop_ci"):
            d[k] = list(d[k])
        d["drop_pts"] = 100.0 * self.drop
        d["drop_ci_pts"] = [100.0 * v for v in self.drop_ci]
        return d

    def summary(self) -> str:
        lo, hi = self.drop_ci
        s = (f"acc {100 * self.accuracy:.2f} % [{100 * self.accuracy_ci[0]:.2f}, {100 * self.accuracy_ci[1]:.2f}] "
             f"vs fp32 {100 * self.reference_accuracy:.2f} %; drop {100 * self.drop:+.2f} pts "
             f"[{100 * lo:+.2f}, {100 * hi:+.2f}] (n={self.n}, b={self.b}, c={self.c}, McNemar p={self.mcnemar_p:.3g}); "
             f"top-1 agreement {100 * self.top1_agreement:.2f} %, KL {self.kl_mean:.2e}")
        if self.verdict is not None:
            s += f"; {self.verdict} at tolerance {self.tolerance_pts:g} pts"
            if self.n_to_decide is not None:
                s += f" (n ~ {self.n_to_decide} would decide)"
        return s


def compare(ref_logits, logits, y_true, num_classes: int | None = None, *, tolerance_pts: float | None = None,
            confidence: float = 0.95) -> Retention:
    """:class:`Retention` of ``logits`` (the variant) against ``ref_logits`` (fp32) on labels
    ``y_true``. ``tolerance_pts``: the largest acceptable accuracy drop in points; without it
    no verdict. The verdict's significance level is ``1 - confidence``."""
    a, v = np.asarray(ref_logits), np.asarray(logits)
    y = np.asarray(y_true, np.int64)
    if a.ndim != 2 or a.shape != v.shape or len(y) != len(a):
        raise BadInput(f"need [N, C] logits of one shape and N labels, got {a.shape}, {v.shape}, {y.shape}")
    n = len(y)
    if n == 0:
        raise BadInput("retention of an empty set is undefined")
    ra, rv = a.argmax(1) == y, v.argmax(1) == y
    n11, b = int((ra & rv).sum()), int((ra & ~rv).sum())
    c, n00 = int((~ra & rv).sum()), int((~ra & ~rv).sum())
    acc, acc_ref = (n11 + c) / n, (n11 + b) / n
    drop_ci = paired_difference_ci(n11, b, c, n00, confidence)
    tol = None if tolerance_pts is None else float(tolerance_pts) / 100.0
    alpha = 1.0 - confidence
    verdict_ = None if tol is None else verdict(n11, b, c, n00, tol, alpha)
    return Retention(
        n=n, accuracy=acc, accuracy_ci=wilson_interval(n11 + c, n, confidence), reference_accuracy=acc_ref,
        reference_accuracy_ci=wilson_interval(n11 + b, n, confidence), accuracy_delta=(c - b) / n, drop=(b - c) / n,
        drop_ci=drop_ci, both_right=n11, b=b, c=c, both_wrong=n00, mcnemar_p=mcnemar_exact(b, c),
        top1_agreement=float((a.argmax(1) == v.argmax(1)).mean()), kl_mean=float(kl_from_logits(a, v).mean()),
        logit_cosine=logit_cosine(a, v), f1=None if num_classes is None else macro_f1(y, v.argmax(1), num_classes),
        confidence=confidence, tolerance_pts=None if tol is None else float(tolerance_pts),
        verdict=verdict_, equivalent=None if tol is None else bool(drop_ci[1] <= tol + 1e-12),
        n_to_decide=n_to_decide(n11, b, c, n00, tol, alpha) if verdict_ == "inconclusive" else None)


def retention(ref_logits, logits, y_true, num_classes: int, *, tolerance_pts: float | None = None) -> dict:
    """Accuracy retention of a variant against its fp32 reference on the same samples: the
    point figures (``accuracy``, ``f1``, ``accuracy_delta`` = variant minus reference,
    ``top1_agreement``, ``logit_cosine``, ``n_samples``) and, under ``stats``, everything of
    :func:`compare` (Wilson intervals, the paired table and exact McNemar
    p-value, the drop's interval, KL divergence and, given ``tolerance_pts``, the verdict)."""
    r = compare(ref_logits, logits, y_true, num_classes, tolerance_pts=tolerance_pts)
    return {
        "stats": r.to_dict(),
        "accuracy": r.accuracy,
        "f1": r.f1,
        "accuracy_delta": r.accuracy_delta,
        "top1_agreement": r.top1_agreement,
        "logit_cosine": r.logit_cosine,
        "n_samples": r.n,
    }
