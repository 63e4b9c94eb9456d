"""The accuracy-aware fallback of static int8: settings tried cheapest first, and a measured
per-layer sensitivity.

When the first static int8 build of a trained model loses more than the tolerance, the
fallback tries, in this order, stopping at the first attempt within the tolerance:

1. ``calibration``: other activation ranges for the same graph, at no cost in int8 coverage or
   speed: ONNX Runtime percentile (99.99, 99.9), entropy and moving-average MinMax; torch.ao's
   histogram (L2 range search) and moving-average MinMax observers.
2. ``activation`` (ONNX Runtime): the other activation type (U8S8 <-> S8S8).
3. ``weights``: 8-bit weights without saturation where the host's int8 saturates (x86 without
   VNNI: uint8 weights and no ``reduce_range``, ONNX Runtime's documented remedy), else
   ``reduce_range`` (7-bit weights); per-tensor instead of per-channel weights.
4. ``sensitive-layers``: the layers whose float version helps most, ranked by a *measured*
   sensitivity (as NNCF's accuracy control ranks them): each compute layer is kept in float on
   its own, the model is re-quantised with the best settings so far and its mean KL divergence
   from fp32 is measured on held-out samples; the top 1, 2 and 3 are kept in float in turn.
5. ``named-scopes``: the scopes the paper's architecture makes suspect (the ratio stream's first
   convolution, the differential branch, the head), the old fallback, last.

Each attempt after the first builds on the best attempt so far (smallest drop). None within
tolerance: the attempt with the smallest drop is kept and judged as it is. Every attempt is
recorded with what it cost in int8 MAC share and what it bought back in accuracy. The attempts
are judged on the held-out samples the record reports, so the chosen variant's reported drop is
the best of the attempts tried (``selection`` in the record says how many).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace

import numpy as np

#: one fallback's time limit (s), every attempt and the sensitivity ranking together
FALLBACK_BUDGET_S = 240.0
#: the ranking measures at most this many held-out samples, and stops after this many seconds
RANK_SAMPLES = 256
RANK_BUDGET_S = 90.0
#: at most this many ranked layers are kept in float
MAX_FLOAT_LAYERS = 3
STAGES = ("default", "calibration", "activation", "weights", "sensitive-layers", "named-scopes")


@dataclass(frozen=True)
class Attempt:
    """The settings of one static int8 build. ``activation`` None: ONNX Runtime's ``auto``
    choice (or the requested type); ``excluded``: module scopes kept in float."""
    label: str = "default"
    stage: str = "default"
    calibration: str = "minmax"
    percentile: float | None = None
    moving_average: bool = False
    activation: str | None = None
    weight: str = "int8"
    reduce_range: bool = False
    per_channel: bool = True
    excluded: tuple[str, ...] = ()

    def but(self, label: str, stage: str, **changes) -> Attempt:
        return replace(self, label=label, stage=stage, **changes)

    @property
    def calibration_key(self) -> str:
        """What the activation ranges depend on (a calibration cache is valid for one key)."""
        pct = "" if self.percentile is None else f"-p{self.percentile:g}"
        return f"{self.calibration}{pct}{'-movavg' if self.moving_average else ''}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["excluded"] = list(self.excluded)
        return d


def _knobs(runtime: str) -> tuple[str, ...]:
    """What of ``runtime``'s int8 build the ladder may turn (the catalog's ``int8_knobs``)."""
    from .. import catalog
    info = catalog.info(runtime)
    return () if info is None else info.int8_knobs


def calibration_steps(runtime: str) -> list[dict]:
    """Stage 1: other activation ranges (keyword changes of an :class:`Attempt`)."""
    if "calibration-levels" in _knobs(runtime):
        return [dict(calibration="percentile", percentile=99.99), dict(calibration="percentile", percentile=99.9),
                dict(calibration="entropy"), dict(calibration="minmax", moving_average=True)]
    return [dict(calibration="percentile"), dict(calibration="minmax", moving_average=True)]


def _describe(changes: dict) -> str:
    if changes.get("percentile") is not None:
        return f"percentile {changes['percentile']:g} calibration"
    if changes.get("moving_average"):
        return "moving-average MinMax calibration"
    if "calibration" in changes:
        return {"percentile": "histogram calibration", "entropy": "entropy calibration"}.get(
            changes["calibration"], f"{changes['calibration']} calibration")
    return ", ".join(f"{k}={v}" for k, v in changes.items())


def ladder(runtime: str, *, saturates: bool, ranked: Callable[[Attempt], list[str]],
           named_scopes: tuple[str, ...]) -> list[Callable[[Attempt], list[Attempt]]]:
    """The stages after the first build: each maps the best attempt so far to the attempts to try.
    ``ranked(best)`` gives the layers to keep in float, most helpful first (measured lazily, only
    if the stage is reached); ``saturates``: the host's U8S8 products can saturate. The stages a
    runtime's build cannot take (the catalog's ``int8_knobs``) give no attempt."""
    knobs = _knobs(runtime)

    def calibration(best: Attempt) -> list[Attempt]:
        return [best.but(_describe(c), "calibration", **c) for c in calibration_steps(runtime)
                if any(getattr(best, k) != v for k, v in c.items())]

    def activation(best: Attempt) -> list[Attempt]:
        if "activation" not in knobs or best.activation is None:
            return []
        other = "int8" if best.activation == "uint8" else "uint8"
        return [best.but(f"{other} activations", "activation", activation=other)]

    def weights(best: Attempt) -> list[Attempt]:
        out = []
        if "weight-type" in knobs and saturates and best.activation == "uint8":
            out.append(best.but("uint8 weights, 8-bit without saturation (U8U8)", "weights", weight="uint8",
                                reduce_range=False))
        elif not saturates and not best.reduce_range:
            out.append(best.but("7-bit weights (reduce_range)", "weights", reduce_range=True))
        if "weight-type" in knobs:
            out.append(best.but("per-tensor weights", "weights", per_channel=False))
        return out

    def sensitive(best: Attempt) -> list[Attempt]:
        layers = [s for s in ranked(best) if s not in best.excluded][:MAX_FLOAT_LAYERS]
        return [best.but(f"{', '.join(layers[:k])} in float (measured sensitivity)", "sensitive-layers",
                         excluded=tuple(dict.fromkeys((*best.excluded, *layers[:k])))) for k in range(1, len(layers) + 1)]

    def named(best: Attempt) -> list[Attempt]:
        extra = [s for s in named_scopes if s not in best.excluded]
        if not extra:
            return []
        return [best.but(f"{', '.join(extra)} in float", "named-scopes",
                         excluded=tuple(dict.fromkeys((*best.excluded, *extra))))]

    return [calibration, activation, weights, sensitive, named]


def climb(first, build: Callable[[Attempt], object], passes: Callable[[object], bool],
          drop: Callable[[object], float], stages: Iterable[Callable[[Attempt], list[Attempt]]], *,
          budget_s: float = FALLBACK_BUDGET_S, clock=time.perf_counter) -> tuple[object, list, str]:
    """Try the ``stages`` after a ``first`` build that failed; ``build(attempt)`` returns a build
    with ``.attempt``. Returns ``(chosen, every build in order, why)``: the first within
    tolerance, else the one with the smallest drop (the earliest on a tie)."""
    deadline = clock() + budget_s
    builds = [first]

    def best():
        return min(builds, key=lambda b: (round(drop(b), 9), builds.index(b)))

    for stage in stages:
        for att in stage(best().attempt):
            if clock() > deadline:
                return best(), builds, f"time limit of {budget_s:g} s reached after {len(builds)} attempts"
            b = build(att)
            builds.append(b)
            if passes(b):
                return b, builds, f"first attempt within the tolerance ({len(builds)} attempts, cheapest first)"
    return best(), builds, f"no attempt within the tolerance ({len(builds)} tried): the smallest drop kept"


def mean_kl(ref_logits: np.ndarray, logits: np.ndarray) -> float:
    """Mean KL(softmax(ref) || softmax(logits)) over samples."""
    def log_softmax(z):
        z = np.asarray(z, dtype=np.float64)
        z = z - z.max(1, keepdims=True)
        return z - np.log(np.exp(z).sum(1, keepdims=True))
    lp, lq = log_softmax(ref_logits), log_softmax(logits)
    return float((np.exp(lp) * (lp - lq)).sum(1).mean())


def rank_layers(candidates: list[str], logits_of: Callable[[Attempt], np.ndarray], base: Attempt,
                ref: np.ndarray, *, budget_s: float = RANK_BUDGET_S, clock=time.perf_counter) -> dict:
    """Measured sensitivity: for each candidate scope, the mean KL from fp32 (``ref``) of the
    model re-quantised with ``base`` plus that scope in float. Returns ``{"base_kl", "layers":
    [{"scope", "kl", "gain"}] best first (only those that lower the KL), "measured", "of",
    "seconds"}``; stops at ``budget_s`` (what was measured is ranked)."""
    t0 = clock()
    base_kl = mean_kl(ref, logits_of(base))
    rows = []
    for scope in candidates:
        if clock() - t0 > budget_s:
            break
        kl = mean_kl(ref, logits_of(base.but(f"rank {scope}", "sensitive-layers",
                                              excluded=tuple(dict.fromkeys((*base.excluded, scope))))))
        rows.append({"scope": scope, "kl": kl, "gain": base_kl - kl})
    rows.sort(key=lambda r: r["kl"])
    return {"base_kl": base_kl, "layers": [r for r in rows if r["gain"] > 0], "measured": len(rows),
            "of": len(candidates), "seconds": round(clock() - t0, 2)}


__all__ = ["Attempt", "FALLBACK_BUDGET_S", "MAX_FLOAT_LAYERS", "STAGES", "calibration_steps", "climb", "ladder",
           "mean_kl", "rank_layers"]
