"""Records that cross seams (DESIGN.md section 4): one shape per kind, built in one place.

:class:`ArtifactRecord` is one artifact of an export's manifest: identity (path, runtime,
precision), integrity (sha256, bytes, companion files), status, its :class:`Parity` with eager
PyTorch (fp32 artifacts), its :class:`Retention` against fp32 (accuracy, agreement and the
paired statistics of :mod:`drift_edge.retention`), its int8 multiply-add share, and a read-only
``extras`` mapping for what one runtime records of its own (OpenVINO's execution precision,
ONNX Runtime's optimised-graph census, pt2's compile ISA, a fallback's attempts).

- :meth:`ArtifactRecord.to_dict` is the manifest contract (docs/interfaces.md): the same keys a
  record has always had, in the same places.
- :func:`record_problems` is the manifest's per-record validator; its checks follow the fields.
- :meth:`ArtifactRecord.from_dict` reads a record of any manifest drift-edge wrote (one written
  before this class existed included: fp32 records used to keep their statistics under
  ``stats``, now under ``retention`` like every other record).
- :meth:`ArtifactRecord.from_producer` is where the export turns what each runtime's exporter or
  quantiser returned into the record it writes: defaults filled one way (fp32 runs no int8
  multiply-add), accuracy redacted once for random-init weights, and a producer that wrote a
  broken record is an internal error, not a manifest.

Only the standard library is imported here: the deploy path reads records without torch. The
record types stay in one module (past 400 lines) so that the JSON contracts other tools read
(manifest records, verdicts) are read and changed in one place.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import PurePath
from types import MappingProxyType
from typing import Any, Mapping

from . import catalog
from .errors import InternalError

#: the built-in runtimes of artifact files (a plugin adds its own: :func:`drift_edge.catalog.artifact_runtimes`)
RUNTIMES = catalog.BUILTIN_ARTIFACT_RUNTIMES
PRECISIONS = ("fp32", "bf16", "int8-dynamic", "int8-static")
#: statuses of a record whose file may exist (``failed``/``skipped`` records usually have none)
STATUSES = ("ok", "failed-validation", "failed-tolerance", "inconclusive", "failed", "skipped")
#: record fields that are fractions (a share, an agreement, an accuracy)
SHARES = ("int8_mac_share", "top1_agreement", "accuracy", "f1")
#: what a retention's statistics may show on random-init weights: nothing that needs labels
RANDOM_SAFE = ("n", "top1_agreement", "kl_mean", "logit_cosine")
#: the point figures of a retention, stored flat in the record
RETENTION_FIELDS = ("accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine")
PARITY_FIELDS = ("max_abs", "max_rel", "top1_agreement", "ties", "batches", "n_samples", "tolerance", "per_batch")
#: the manifest's key order: identity, integrity, status, then what was measured
_ORDER = ("path", "runtime", "precision", "sha256", "bytes", "status", "parity", *RETENTION_FIELDS,
          "int8_mac_share")
_OPTIONAL = ("parity", "retention", "companions", "reason", "error", "failure")
_TYPED = frozenset(_ORDER) | {"retention", "stats", "companions", "reason", "error", "failure"}
#: a sha256 as every record and bundle writes it: 64 lower-case hex digits
SHA256_HEX = re.compile(r"^[0-9a-f]{64}$")


def is_int(v) -> bool:
    """An int that is not a bool (JSON's ``true`` reads as 1 otherwise)."""
    return isinstance(v, int) and not isinstance(v, bool)


def is_finite_number(v) -> bool:
    """An int or float, not a bool, and finite."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def plain_relative(rel) -> bool:
    """A path that stays inside the folder it is relative to, by its spelling alone."""
    return (isinstance(rel, str) and bool(rel) and not os.path.isabs(rel) and not rel.startswith(("/", "\\"))
            and ".." not in PurePath(rel).parts and "\x00" not in rel and PurePath(rel).parts != ())


def file_problems(rec: Mapping, where: str, *, need_file: bool) -> list[str]:
    """Problems with a file reference (``path``, ``sha256``, ``bytes``) of a manifest."""
    errs = []
    p = rec.get("path")
    if not isinstance(p, str) or not p:
        return [f"{where}.path must be a non-empty relative path"]
    if not plain_relative(p):
        errs.append(f"{where}.path {p!r} is not a plain relative path inside the export folder; refused")
    sha, size = rec.get("sha256"), rec.get("bytes")
    if need_file or sha is not None or size is not None:
        if not isinstance(sha, str) or not SHA256_HEX.match(sha):
            errs.append(f"{where}.sha256 must be 64 hex digits (got {sha!r}); an artifact without its hash "
                        "cannot be verified")
        if not is_int(size) or size < 0:
            errs.append(f"{where}.bytes must be a non-negative integer (got {size!r})")
    return errs


def record_problems(a, where: str) -> list[str]:
    """Problems with one artifact record of a manifest (empty when :meth:`ArtifactRecord.from_dict`
    can read it): the checks of its fields."""
    if not isinstance(a, Mapping):
        return [f"{where} is not an object"]
    errs = []
    for f in SHARES:
        v = a.get(f)
        if v is not None and not (_is_number(v) and 0.0 <= v <= 1.0):
            errs.append(f"{where}.{f} must be a fraction in [0, 1] or null, got {v!r}")
    for f in ("accuracy_delta", "logit_cosine"):
        v = a.get(f)
        if v is not None and not _is_number(v):
            errs.append(f"{where}.{f} must be a number or null, got {v!r}")
    if not catalog.is_artifact_runtime(a.get("runtime")):
        errs.append(f"{where}.runtime {a.get('runtime')!r} is not one of {', '.join(catalog.artifact_runtimes())}")
    if a.get("precision") not in PRECISIONS:
        errs.append(f"{where}.precision {a.get('precision')!r} is not one of {', '.join(PRECISIONS)}")
    status = a.get("status", "ok")
    if status not in STATUSES:
        errs.append(f"{where}.status {status!r} is not one of {', '.join(STATUSES)}")
    errs += file_problems(a, where, need_file=status == "ok")
    for f in ("parity", "retention", "stats"):
        if a.get(f) is not None and not isinstance(a.get(f), Mapping):
            errs.append(f"{where}.{f} must be an object or null")
    for f in ("reason", "error", "failure"):
        if a.get(f) is not None and not isinstance(a.get(f), str):
            errs.append(f"{where}.{f} must be a string or null")
    comps = a.get("companions", [])
    if not isinstance(comps, list):
        errs.append(f"{where}.companions must be a list")
        return errs
    for j, c in enumerate(comps):
        if not isinstance(c, Mapping):
            errs.append(f"{where}.companions[{j}] is not an object")
        else:
            errs += file_problems(c, f"{where}.companions[{j}]", need_file=a.get("sha256") is not None)
    return errs


def _frozen(d: Mapping | None) -> Mapping | None:
    return None if d is None else MappingProxyType(dict(d))


@dataclass(frozen=True)
class FileRef:
    """A file of an export: where it is (relative to the folder) and what it must hash to."""
    path: str
    sha256: str | None = None
    bytes: int | None = None

    def to_dict(self) -> dict:
        return {"path": self.path, "sha256": self.sha256, "bytes": self.bytes}


@dataclass(frozen=True)
class Parity:
    """An fp32 artifact against eager PyTorch on the same inputs (drift_edge.parity)."""
    max_abs: float | None = None
    max_rel: float | None = None
    top1_agreement: float | None = None
    ties: int | None = None
    batches: tuple = ()
    n_samples: int | None = None
    tolerance: Any = None
    per_batch: Any = None
    more: Mapping = field(default_factory=dict)     # a key this class does not name, kept as written
    keys: tuple[str, ...] = PARITY_FIELDS           # the keys written, in order (a runtime may write fewer)

    @classmethod
    def from_dict(cls, d: Mapping) -> Parity:
        known = {k: d[k] for k in PARITY_FIELDS if k in d}
        if isinstance(known.get("batches"), list):
            known["batches"] = tuple(known["batches"])
        return cls(**known, more=_frozen({k: v for k, v in d.items() if k not in PARITY_FIELDS}), keys=tuple(d))

    def to_dict(self) -> dict:
        out = {}
        for k in self.keys:
            out[k] = self.more[k] if k in self.more else getattr(self, k)
        if "batches" in out and isinstance(out["batches"], tuple):
            out["batches"] = list(out["batches"])
        return out


@dataclass(frozen=True)
class Retention:
    """A variant against its fp32 reference on the same held-out samples: the point figures and,
    in ``stats``, :func:`drift_edge.retention.compare`'s intervals, paired table and verdict."""
    accuracy: float | None = None
    f1: float | None = None
    accuracy_delta: float | None = None
    top1_agreement: float | None = None
    logit_cosine: float | None = None
    stats: Mapping | None = None

    @property
    def verdict(self) -> str | None:
        return (self.stats or {}).get("verdict")

    @property
    def empty(self) -> bool:
        return self.stats is None and all(getattr(self, k) is None for k in RETENTION_FIELDS)

    def redacted(self) -> Retention:
        """What random-init weights may show: agreement and cosine, never an accuracy (their
        labels mean nothing)."""
        stats = None if self.stats is None else {k: self.stats[k] for k in RANDOM_SAFE if k in self.stats}
        return replace(self, accuracy=None, f1=None, accuracy_delta=None, stats=_frozen(stats))


@dataclass(frozen=True)
class ArtifactRecord:
    """One artifact of a manifest. Build it with :meth:`from_producer` (export),
    :meth:`from_dict` (a manifest read back) or :meth:`skipped`; read it by attribute."""
    path: str
    runtime: str
    precision: str
    status: str = "ok"
    sha256: str | None = None
    bytes: int | None = None
    companions: tuple[FileRef, ...] = ()
    parity: Parity | None = None
    retention: Retention = field(default_factory=Retention)
    int8_mac_share: float | None = None
    reason: str | None = None          # why it was skipped
    error: str | None = None           # why it failed to build
    failure: str | None = None         # why it failed its tolerance, or is inconclusive
    extras: Mapping = field(default_factory=dict, repr=False)   # per runtime, as written
    #: the optional keys (parity, retention, companions, reason, error, failure) the record was
    #: written with even where empty (``"parity": null``): to_dict writes them back the same way
    written: frozenset = field(default=frozenset(), repr=False)

    # ------------------------------------------------------------ reading
    @classmethod
    def from_dict(cls, d: Mapping, where: str = "record") -> ArtifactRecord:
        """A manifest record; BadInput naming the first problem (:func:`record_problems`)."""
        errs = record_problems(d, where)
        if errs:
            from .errors import BadInput
            raise BadInput(errs[0] + (f" (+{len(errs) - 1} more problems)" if len(errs) > 1 else ""))
        return cls._parse(d)

    @classmethod
    def from_valid(cls, d: Mapping) -> ArtifactRecord:
        """A record :func:`record_problems` has already passed (``artifacts.validate_manifest``
        checks every record of a manifest before it is read): not checked twice."""
        return cls._parse(d)

    @classmethod
    def _parse(cls, d: Mapping) -> ArtifactRecord:
        # one home for the statistics: ``retention`` (an older fp32 record kept them under
        # ``stats``; a pt2 int8 record wrote both, the same table twice)
        stats = d.get("retention") if d.get("retention") is not None else d.get("stats")
        extras = {k: v for k, v in d.items() if k not in _TYPED}
        return cls(path=d["path"], runtime=d["runtime"], precision=d["precision"], status=d.get("status", "ok"),
                   sha256=d.get("sha256"), bytes=d.get("bytes"),
                   companions=tuple(FileRef(c["path"], c.get("sha256"), c.get("bytes"))
                                    for c in d.get("companions") or ()),
                   parity=None if d.get("parity") is None else Parity.from_dict(d["parity"]),
                   retention=Retention(**{k: d.get(k) for k in RETENTION_FIELDS}, stats=_frozen(stats)),
                   int8_mac_share=d.get("int8_mac_share"), reason=d.get("reason"), error=d.get("error"),
                   failure=d.get("failure"), extras=MappingProxyType(extras),
                   written=frozenset(k for k in _OPTIONAL if k in d) | ({"retention"} if "stats" in d else set()))

    @classmethod
    def from_producer(cls, d: Mapping, *, weights: str) -> ArtifactRecord:
        """The record the export writes from what a runtime's exporter or quantiser returned: an
        fp32 artifact with a file runs no int8 multiply-add (0.0, as every fp32 record says), and
        random-init weights never carry an accuracy. InternalError when the producer's record is
        not one a manifest may hold: that is a bug in the producer."""
        errs = record_problems(d, f"{d.get('runtime', '?')}:{d.get('precision', '?')} record")
        if errs:
            raise InternalError(f"an exporter returned a malformed artifact record: {errs[0]}")
        rec = cls._parse(d)
        if rec.precision == "fp32" and rec.int8_mac_share is None and rec.has_file:
            rec = replace(rec, int8_mac_share=0.0)
        if weights == "random-init":
            rec = replace(rec, retention=rec.retention.redacted())
        return rec

    @classmethod
    def skipped(cls, path: str, runtime: str, precision: str, reason: str, **extra) -> ArtifactRecord:
        """An artifact this host cannot build or run (OpenVINO bf16 without bf16, a ``.pt2``
        without a C++ compiler, a runtime that does not install): nothing built, measured or
        judged, and reported as skipped with ``reason``, never as failed."""
        return cls(path=path, runtime=runtime, precision=precision, status="skipped", reason=reason,
                   extras=MappingProxyType(dict(extra)), written=frozenset({"parity"}))

    # ------------------------------------------------------------ the contract
    def to_dict(self) -> dict:
        """The manifest record (docs/interfaces.md)."""
        r = self.retention
        out = {"path": self.path, "runtime": self.runtime, "precision": self.precision, "sha256": self.sha256,
               "bytes": self.bytes, "status": self.status}
        if self.parity is not None or "parity" in self.written:
            out["parity"] = None if self.parity is None else self.parity.to_dict()
        out.update({k: getattr(r, k) for k in RETENTION_FIELDS})
        out["int8_mac_share"] = self.int8_mac_share
        if r.stats is not None or "retention" in self.written:
            out["retention"] = None if r.stats is None else dict(r.stats)
        for k in ("reason", "error", "failure"):
            if getattr(self, k) is not None or k in self.written:
                out[k] = getattr(self, k)
        if self.companions or "companions" in self.written:
            out["companions"] = [c.to_dict() for c in self.companions]
        out.update(self.extras)
        return out

    # ------------------------------------------------------------ what consumers ask
    @property
    def key(self) -> tuple[str, str]:
        return (self.runtime, self.precision)

    @property
    def has_file(self) -> bool:
        """A file was written (and is listed with its hash)."""
        return self.sha256 is not None

    @property
    def is_int8(self) -> bool:
        return self.precision.startswith("int8")

    @property
    def total_bytes(self) -> int:
        """The file plus its companions (OpenVINO's ``.bin`` holds the weights of the ``.xml``)."""
        return int(self.bytes or 0) + sum(int(c.bytes or 0) for c in self.companions)

    @property
    def why_not_ok(self) -> str | None:
        """The one line that says why the status is not ``ok`` (None when it is)."""
        if self.status == "ok":
            return None
        return self.error or self.failure or (self.reason if self.status == "skipped" else None)

    def extra(self, key: str, default=None):
        return self.extras.get(key, default)


#: what a record's ``tolerance`` says where no accuracy is judged (random-init weights)
NOT_APPLIED = "not-applied"


def tolerance_field(judged: bool, tolerance_pts: float):
    """A record's ``tolerance``: the accuracy drop it was judged against, where it was judged
    (trained weights), else :data:`NOT_APPLIED`. The one rule of every producer."""
    return {"max_accuracy_drop_pts": float(tolerance_pts)} if judged else NOT_APPLIED


def skipped_artifact(path: str, runtime: str, precision: str, reason: str, **extra) -> dict:
    """The manifest dict of :meth:`ArtifactRecord.skipped` (for producers that still return dicts)."""
    return ArtifactRecord.skipped(path, runtime, precision, reason, **extra).to_dict()


# ---------------------------------------------------------------- check verdicts
#: what every verdict says (``drift-edge check --json``: ``verdicts[]``, docs/interfaces.md)
VERDICT_FIELDS = ("budget", "kind", "arch", "variant", "threads", "metric", "budget_value", "measured", "unit",
                  "margin", "verdict", "source")
#: what a verdict says where it applies: a relative budget's reference, the bench record's status
#: and rounds, an accuracy budget's paired test, the host class, a note
VERDICT_DETAILS = ("reference", "measured_ms", "reference_ms", "status", "noisy", "rounds", "rule", "n", "b", "c",
                   "drop_ci_pts", "mcnemar_p", "claimed_drop_pts", "n_to_decide", "host_class", "host_classes",
                   "remeasured", "note")


@dataclass(frozen=True)
class Verdict:
    """One budget judged for one (arch, variant, thread count): built by
    :func:`drift_edge.check.evaluate` from its working rows, read by attribute by the console
    table, the summaries, the exit code and the report. ``to_dict`` is the JSON contract: the
    fields of :data:`VERDICT_FIELDS` always, each of :data:`VERDICT_DETAILS` where it was stated."""
    budget: str
    kind: str
    arch: str
    runtime: str
    precision: str
    threads: int | None
    metric: str
    budget_value: float | None
    measured: float | None
    unit: str
    margin: float | None
    verdict: str                      # pass | FAIL | missing | n/a | inconclusive | no budget for host class
    source: str | None = None
    reference: str | None = None
    measured_ms: float | None = None
    reference_ms: float | None = None
    status: str | None = None
    noisy: bool | None = None
    rounds: int | None = None
    rule: str | None = None
    n: int | None = None
    b: int | None = None
    c: int | None = None
    drop_ci_pts: tuple | None = None
    mcnemar_p: float | None = None
    claimed_drop_pts: float | None = None
    n_to_decide: int | None = None
    host_class: str | None = None
    host_classes: tuple | None = None
    remeasured: bool | None = None
    note: str | None = None
    stated: frozenset = field(default=frozenset(), repr=False)   # the details this verdict states

    @classmethod
    def from_dict(cls, d: Mapping) -> Verdict:
        unknown = set(d) - set(VERDICT_FIELDS) - set(VERDICT_DETAILS)
        if unknown:
            raise InternalError(f"a verdict with fields no Verdict has: {', '.join(sorted(unknown))}")
        kw = {k: d.get(k) for k in (*VERDICT_FIELDS, *VERDICT_DETAILS) if k in d}
        kw["runtime"], _, kw["precision"] = str(kw.pop("variant", "")).partition(":")   # the file's "rt:prec"
        for k in ("drop_ci_pts", "host_classes"):
            if isinstance(kw.get(k), list):
                kw[k] = tuple(kw[k])
        return cls(**kw, stated=frozenset(k for k in VERDICT_DETAILS if k in d))

    def updated(self, **kw) -> Verdict:
        """This verdict with ``kw`` changed (a detail given is stated from now on)."""
        return replace(self, **kw, stated=self.stated | {k for k in kw if k in VERDICT_DETAILS})

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in VERDICT_FIELDS}
        for k in VERDICT_DETAILS:
            if k in self.stated:
                v = getattr(self, k)
                out[k] = list(v) if isinstance(v, tuple) else v
        return out

    @property
    def key(self) -> tuple:
        return (self.budget, self.arch, self.variant, self.threads, self.metric)

    @property
    def variant(self) -> str:
        """``runtime:precision``, as results files and profiles name a variant."""
        return f"{self.runtime}:{self.precision}"

    @property
    def runtime_precision(self) -> tuple[str, str]:
        return self.runtime, self.precision
