"""What the int8 variants of an export are asked to be: the modes, the runtimes, the weights, the
scopes the fallback may keep in float and one frozen :class:`QuantSettings` (build with
:meth:`QuantSettings.create`, which validates and raises BadInput)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .. import catalog
from ..errors import BadInput
from ..hostinfo import int8_saturates
from .fallback import FALLBACK_BUDGET_S, STAGES, Attempt

MODES = ("dynamic", "static")
#: the calibration methods a build may name (ONNX Runtime's ``CalibrationMethod`` names; torch.ao
#: and PT2E map percentile/entropy to their histogram observer)
CALIBRATION_NAMES = ("minmax", "percentile", "entropy")
#: ONNX Runtime's int8 activation type: ``auto`` measures both (backends/onnxruntime/activation.py)
ACTIVATION_CHOICES = ("auto", "uint8", "int8")
WEIGHTS = ("trained", "random-init")
# Kept in float by the accuracy-aware fallback: the first convolution of the ratio stream, the
# differential branch (|F_X - F_R| and its conv) and the MLP head.
SENSITIVE_SCOPES = ("enc_r.stem.0", "diff", "head")


def artifact_name(mode: str, runtime: str) -> str:
    """The file name of ``runtime``'s ``int8-<mode>`` artifact (the catalog's ``artifacts``)."""
    return catalog.info(runtime).artifacts[f"int8-{mode}"]


def check_method(calibration: str) -> str:
    key = str(calibration).lower()
    if key not in CALIBRATION_NAMES:
        raise BadInput(f"unknown calibration {calibration!r}; valid: {', '.join(CALIBRATION_NAMES)}")
    return key


def check_activation(name: str) -> str:
    key = str(name).lower()
    if key not in ACTIVATION_CHOICES:
        raise BadInput(f"ort_activation must be one of {', '.join(ACTIVATION_CHOICES)}, got {name!r}")
    return key


@dataclass(frozen=True)
class TimingPlan:
    """How ``auto`` times the candidates: batch 1, ``rounds`` rounds, each running every candidate
    ``runs_per_round`` times in turn (A,B,A,B...), p50 = median of the per-round medians.
    Within ``tie_margin`` (relative) the candidate with fewer float convolutions after ORT
    optimisation wins, then the host's default (backends/onnxruntime/activation.host_default)."""
    threads: int = 1
    rounds: int = 5
    runs_per_round: int = 3
    warmup: int = 2
    tie_margin: float = 0.05


def check_weights(weights: str) -> str:
    if weights not in WEIGHTS:
        raise BadInput(f"weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    return weights


def _parse_modes(modes) -> tuple[str, ...]:
    items = tuple(m.strip() for m in (modes.split(",") if isinstance(modes, str) else modes) if m.strip())
    bad = [m for m in items if m not in MODES]
    if bad:
        raise BadInput(f"unknown quantisation mode {bad[0]!r}; valid: {', '.join(MODES)}")
    return items


def _parse_stages(stages) -> tuple[str, ...]:
    items = tuple(stages)
    bad = [x for x in items if x not in STAGES[1:]]
    if bad:
        raise BadInput(f"unknown fallback stage {bad[0]!r}; valid: {', '.join(STAGES[1:])}")
    return items


@dataclass(frozen=True)
class QuantSettings:
    """What to build and how to judge it. Build with :meth:`create` (validates, raises BadInput).

    ``ort_activation``: ``"auto"`` measures U8S8 against S8S8 on this host (see
    :mod:`drift_edge.backends.onnxruntime.activation`), ``"uint8"``/``"int8"`` force one.
    ``reduce_range`` (7-bit weights) defaults to hosts without VNNI. ``timing`` is how ``auto``
    measures."""
    modes: tuple[str, ...] = MODES
    calibration: str = "minmax"
    tolerance_pts: float = 1.0
    weights: str = "trained"
    n_calib: int | None = None
    ort_activation: str = "auto"
    reduce_range: bool = False
    sensitive_scopes: tuple[str, ...] = SENSITIVE_SCOPES
    timing: TimingPlan = field(default_factory=TimingPlan)
    #: the fallback stages to try after a first build beyond the tolerance (drift_edge.quantize.fallback)
    fallback: tuple[str, ...] = STAGES[1:]
    fallback_budget_s: float = FALLBACK_BUDGET_S
    #: module scopes kept in float from the first build on (as NNCF's ``ignored_scope``)
    float_scopes: tuple[str, ...] = ()

    @classmethod
    def create(cls, *, modes=MODES, calibration: str = "minmax", tolerance_pts: float = 1.0,
               weights: str = "trained", n_calib: int | None = None, ort_activation: str = "auto",
               reduce_range: bool | None = None, sensitive_scopes=SENSITIVE_SCOPES,
               timing: TimingPlan | None = None, fallback=STAGES[1:],
               fallback_budget_s: float = FALLBACK_BUDGET_S, float_scopes=()) -> QuantSettings:
        check_weights(weights)
        if n_calib is not None and int(n_calib) < 1:
            raise BadInput(f"n_calib must be >= 1, got {n_calib}")
        return cls(modes=_parse_modes(modes), calibration=check_method(calibration),
                   tolerance_pts=float(tolerance_pts), weights=weights,
                   n_calib=None if n_calib is None else int(n_calib),
                   ort_activation=check_activation(ort_activation),
                   reduce_range=int8_saturates() if reduce_range is None else bool(reduce_range),
                   sensitive_scopes=tuple(sensitive_scopes), timing=timing or TimingPlan(),
                   fallback=_parse_stages(fallback), fallback_budget_s=float(fallback_budget_s),
                   float_scopes=tuple(float_scopes))

    @property
    def judged(self) -> bool:
        """Only trained weights have an accuracy worth judging (and recording)."""
        return self.weights == "trained"

    @property
    def first_attempt(self) -> Attempt:
        return Attempt(calibration=self.calibration, reduce_range=self.reduce_range,
                       excluded=tuple(self.float_scopes))


__all__ = ["MODES", "SENSITIVE_SCOPES", "WEIGHTS", "QuantSettings", "artifact_name", "check_weights"]
