"""One round of a bench: what the parent asks a worker process to time (:class:`RoundSpec`), what
the loaded session says about itself (:class:`SessionInfo`) and what the worker measured
(:class:`Round`), each a frozen record that crosses the process boundary as JSON.

The runner builds a :class:`RoundSpec` and hands the worker :meth:`RoundSpec.to_dict`; the worker
reads it back with :meth:`RoundSpec.from_dict`, builds a :class:`Round` and prints
:meth:`Round.to_dict`; the runner reads that line back with :meth:`Round.parse`, which turns a
line that is not a round (a crashed, hostile or older worker) into a failed round with its reason,
never a traceback in the parent and never a number it cannot stand behind.

Import-light on purpose (the worker imports it before its timer): the standard library only.
"""
from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Mapping

from ..errors import BadInput

_SAMPLES = ("samples_ms", "bare_samples_ms", "wrapper_samples_ms")
#: the most interleaved rounds a bench runs (``--rounds``, a profile's ``measure.rounds``): each is one
#: fresh process per variant and thread count, so more is hours of work, not a better number
MAX_ROUNDS = 1000


def _samples(v, name: str) -> tuple[float, ...]:
    if v is None:
        return ()
    if not isinstance(v, list) or not all(isinstance(s, (int, float)) and not isinstance(s, bool)
                                          and math.isfinite(s) and s >= 0 for s in v):
        raise ValueError(f"{name} is not a list of non-negative milliseconds")
    return tuple(float(s) for s in v)


def _freeze(v):
    """JSON-like ``v`` with its lists as tuples and its objects read-only (what a frozen record holds)."""
    if isinstance(v, list):
        return tuple(_freeze(x) for x in v)
    if isinstance(v, Mapping):
        return MappingProxyType({k: _freeze(x) for k, x in v.items()})
    return v


def _thaw(v):
    """What :func:`_freeze` made, as JSON again (lists and dicts)."""
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    if isinstance(v, Mapping):
        return {k: _thaw(x) for k, x in v.items()}
    return v


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True)
class RoundSpec:
    """What one worker process times: one variant at one thread count, under one stopping rule.

    ``rule`` is :meth:`drift_edge.bench.stats.StopRule.to_dict` (read-only): the worker builds the
    :class:`~drift_edge.bench.stats.StopRule` (:meth:`stop_rule`) only once numpy is imported,
    inside its import timer. ``manifest`` is None for random-init eager weights (``random_init``)."""
    runtime: str
    precision: str
    arch: str
    threads: int
    input_shape: tuple[int, ...]
    rule: Mapping
    preset: str | None = None
    manifest: str | None = None
    random_init: bool = False
    batch: int = 1
    pin: bool = False
    spin: bool = True
    seed: int = 0
    allow_code: bool = False

    def __post_init__(self):
        object.__setattr__(self, "input_shape", tuple(self.input_shape))
        object.__setattr__(self, "rule", MappingProxyType(dict(self.rule)))
        problems = [k for k in ("runtime", "precision", "arch") if not (isinstance(getattr(self, k), str)
                                                                        and getattr(self, k))]
        if not (_is_int(self.threads) and self.threads >= 1):
            problems.append("threads")
        if not (self.input_shape and all(_is_int(d) and d >= 1 for d in self.input_shape)):
            problems.append("input_shape")
        if not (_is_int(self.batch) and self.batch >= 1):
            problems.append("batch")
        if self.manifest is None and not self.random_init:
            problems.append("manifest")
        if problems:
            raise BadInput(f"round spec: {', '.join(problems)} missing or not valid")

    @classmethod
    def from_dict(cls, doc) -> RoundSpec:
        """The spec :meth:`to_dict` wrote; BadInput naming what is missing or unknown."""
        if not isinstance(doc, Mapping):
            raise BadInput(f"round spec: not an object ({type(doc).__name__})")
        names = {f.name for f in fields(cls)}
        required = [f.name for f in fields(cls) if f.default is MISSING]
        missing = [k for k in required if k not in doc]
        unknown = sorted(set(doc) - names)
        if missing or unknown:
            raise BadInput("round spec: " + "; ".join(
                ([f"missing {', '.join(missing)}"] if missing else []) + ([f"unknown {', '.join(unknown)}"] if unknown else [])))
        if not isinstance(doc["rule"], Mapping) or not isinstance(doc["input_shape"], (list, tuple)):
            raise BadInput("round spec: rule must be an object and input_shape a list")
        return cls(**doc)

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["input_shape"], out["rule"] = list(self.input_shape), dict(self.rule)
        return out

    def stop_rule(self):
        """The rule as a :class:`~drift_edge.bench.stats.StopRule` (imports numpy)."""
        from .stats import StopRule
        return StopRule(**self.rule)


@dataclass(frozen=True)
class SessionInfo:
    """What a loaded runtime session says about itself once it ran (``Session.info`` of
    :mod:`drift_edge.backends`), frozen: the threads in force (as read back from the runtime), the
    precision it executes, and everything else it reported (ONNX Runtime's providers and spinning,
    OpenVINO's compilation record, a .pt2's compiled-for threads and ISA...) as said, in
    ``reported``. The runtime's name and the metadata embedded in the artifact are not part of it
    (the round names the runtime; the metadata was checked at load)."""
    threads_requested: int | None = None
    threads_in_force: int | None = None
    interop_threads: int | None = None
    execution_precision: str | None = None
    reported: Mapping = field(default_factory=dict)

    #: ``Session.info`` keys that are not what the session says about how it runs
    NOT_REPORTED = ("runtime", "embedded_metadata")

    @classmethod
    def of(cls, info: Mapping) -> SessionInfo:
        """A session's ``info`` as it stands now (read it after the session ran: some runtimes read
        their thread pool back inside a call)."""
        own = [f.name for f in fields(cls) if f.name != "reported"]
        return cls(**{k: info.get(k) for k in own},
                   reported=_freeze({k: v for k, v in info.items() if k not in own and k not in cls.NOT_REPORTED}))

    def to_dict(self) -> dict:
        """Flat, as the session said it: the named fields, then what else it reported."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "reported"}
        out.update(_thaw(self.reported))
        return out


@dataclass(frozen=True)
class Round:
    """One (variant, thread count) timed in one fresh process, or why it could not be."""
    ok: bool
    error: str | None = None
    arch: str | None = None
    runtime: str | None = None
    precision: str | None = None
    threads_requested: int | None = None
    threads_in_force: int | None = None
    interop_threads: int | None = None
    execution_precision: str | None = None
    verified: bool | None = None
    artifact: str | None = None
    sha256: str | None = None          # the bytes this process loaded (verified against its manifest)
    weights: str | None = None
    import_ms: float | None = None
    load_ms: float | None = None
    first_ms: float | None = None
    cold_start_ms: float | None = None
    samples_ms: tuple[float, ...] = ()         # the headline: Classifier.predict, what deploys
    bare_samples_ms: tuple[float, ...] = ()    # the bare session call
    wrapper_samples_ms: tuple[float, ...] = ()  # Classifier.wrapper_only: what predict adds
    warmup_runs: int | None = None
    stopped_by: str | None = None
    peak_rss_mb: float | None = None
    injected_delay_ms: float | None = None
    info: Mapping = field(default_factory=dict, repr=False)   # everything else the worker said, as said

    @classmethod
    def failed(cls, error: str, **kw) -> Round:
        return cls(ok=False, error=error, **kw)

    @classmethod
    def parse(cls, doc) -> Round:
        """A worker's line as a round; a line that is not one is a failed round saying so."""
        if not isinstance(doc, Mapping):
            return cls.failed(f"the worker's result is not an object ({type(doc).__name__})")
        if not doc.get("ok"):
            rss = doc.get("peak_rss_mb")
            return cls.failed(str(doc.get("error") or "the worker reported no result")[:500],
                              peak_rss_mb=rss if isinstance(rss, (int, float)) and not isinstance(rss, bool) else None)
        names = {f.name for f in fields(cls)} - {"info", "ok"}
        kw = {k: doc[k] for k in names if k in doc}
        try:
            for k in _SAMPLES:
                kw[k] = _samples(doc.get(k), k)
            if not kw["samples_ms"]:
                raise ValueError("samples_ms is empty")
            for k in ("load_ms", "cold_start_ms"):
                v = doc.get(k)
                if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                    raise ValueError(f"{k} is {v!r}, not a duration")
        except ValueError as e:
            return cls.failed(f"the worker's result is malformed: {e}")
        return cls(ok=True, **kw, info=MappingProxyType({k: v for k, v in doc.items() if k not in names | {"ok"}}))

    def to_dict(self) -> dict:
        out = {"ok": self.ok}
        for f in fields(self):
            if f.name in ("ok", "info"):
                continue
            v = getattr(self, f.name)
            if f.name == "error" and v is None:      # a round that went well says no error at all
                continue
            out[f.name] = list(v) if isinstance(v, tuple) else v
        out.update(_thaw(self.info))
        return out

    def refused(self, error: str) -> Round:
        """This round, not kept (its timing is dropped, its reason says why)."""
        return replace(self, ok=False, error=error)
