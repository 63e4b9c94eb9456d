"""One round of a bench: what one worker process measured (``drift_edge.bench.worker``) and hands
its parent as a JSON line. :class:`Round` is that line as a frozen record: the worker builds it
and prints :meth:`Round.to_dict`; the runner reads it back with :meth:`Round.parse`, which turns a
line that is not a round (a crashed, hostile or older worker) into a failed round with its reason,
never a traceback in the parent and never a number it cannot stand behind.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Mapping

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
        out.update(self.info)
        return out

    def refused(self, error: str) -> Round:
        """This round, not kept (its timing is dropped, its reason says why)."""
        return replace(self, ok=False, error=error)
