"""The one ladder driver of every runtime's static int8 (ONNX Runtime, TorchScript, OpenVINO, PT2E).

A runtime gives a ``build(attempt) -> Built`` (its backend's build of one attempt, then the
measurement of the saved file against fp32) and the stages it has (:mod:`.fallback`); the driver
does the rest, the same way for all of them:

- the verdict: :func:`passes` (the rule of :func:`drift_edge.retention.within_tolerance`) decides
  whether the fallback is climbed and where it stops; :func:`tolerance_status` says ``ok``,
  ``failed-tolerance`` or ``inconclusive`` of the kept build;
- the climb (:func:`run_ladder`): the first build, then, only where it is judged and beyond the
  tolerance, the stages cheapest first; the first attempt within the tolerance is kept, else the
  one with the smallest drop (:func:`.fallback.climb`);
- one folder per attempt (:class:`Staging`), the kept file(s) published by rename;
- the record: one attempts table (:func:`record_fallback`) whose rows every runtime shares
  (``label, stage, excluded, accuracy, accuracy_delta, top1_agreement, int8_mac_share, drop_pts,
  bought_back_pts``) plus the columns it names, and the ``fallback`` block.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import traceback
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..fileio import sha256_file
from ..records import RANDOM_SAFE
from ..retention import Judgement, within_tolerance
from .fallback import FALLBACK_BUDGET_S, Attempt, climb

RANDOM_NOTE = "random weights: retention not meaningful"
SELECTION = ("judged on the held-out samples this record reports; the attempts are tried cheapest first and "
             "the first within the tolerance is kept")


# ----------------------------------------------------------------------------- the verdict
def passes(accuracy_delta: float, tolerance_pts: float) -> bool:
    """Whether an accuracy change (a fraction, negative = a drop) is within ``tolerance_pts``: the
    rule of the verdict (:func:`drift_edge.retention.within_tolerance`), which decides every
    runtime's fallback (ONNX Runtime, TorchScript, PT2E, OpenVINO)."""
    return within_tolerance(-float(accuracy_delta), float(tolerance_pts) / 100.0)


def tolerance_status(stats: dict, tolerance_pts: float, suffix: str = "") -> tuple[str, str | None]:
    """``(status, failure)`` from a retention verdict (drift_edge.retention): ``ok`` within
    tolerance; ``failed-tolerance`` only when the drop is beyond it *and* significant (its 95 %
    interval excludes the tolerance, exact McNemar p < 0.05); ``inconclusive`` otherwise, with the
    sample count that would decide."""
    if stats.get("verdict") == "ok":
        return "ok", None
    j = Judgement.of_stats(stats, tolerance_pts)
    return j.verdict, j.explain(against="tolerance", suffix=suffix)


def shown_stats(stats: dict | None, judged: bool) -> dict | None:
    """The retention statistics a record shows: all of them on trained weights; on random
    weights only what does not need meaningful labels (agreement, KL, cosine)."""
    if stats is None:
        return None
    if judged:
        return stats
    return {k: stats.get(k) for k in RANDOM_SAFE}


def kept_suffix(excluded) -> str:
    """What a failure line adds about the scopes a kept build holds in float."""
    return (" after keeping " + ", ".join(excluded) + " in float") if excluded else ""


# ----------------------------------------------------------------------------- one build
@dataclass
class Built:
    """One build attempt of any runtime: its settings, the saved file (a staging copy until
    chosen), what runs in int8 (``census``: ``int8_mac_share`` and the rest), how close it is to
    fp32 (``retention``: ``accuracy_delta``, ``accuracy``, ``top1_agreement``, ...) and what the
    runtime records as is (``extra``)."""
    excluded: list[str]
    census: dict
    retention: dict
    extra: dict = field(default_factory=dict)
    attempt: Attempt = field(default_factory=Attempt)
    path: Path | None = None
    seconds: float = 0.0

    @property
    def drop_pts(self) -> float:
        """The accuracy drop in points (infinite where nothing was measured)."""
        d = self.retention.get("accuracy_delta")
        return float("inf") if d is None else -100.0 * float(d)

    def within(self, tolerance_pts: float) -> bool:
        d = self.retention.get("accuracy_delta")
        return d is None or passes(d, tolerance_pts)


# ----------------------------------------------------------------------------- folders
class Staging:
    """One folder per attempt under a private folder of the output (``Staging.under``), removed
    at the end; the kept attempt's files are published by rename (same file system)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.n = 0

    @classmethod
    @contextmanager
    def under(cls, out_dir: Path, prefix: str):
        root = Path(tempfile.mkdtemp(prefix=prefix, dir=out_dir))
        try:
            yield cls(root)
        finally:
            shutil.rmtree(root, ignore_errors=True)

    def next_number(self) -> int:
        self.n += 1
        return self.n

    def attempt_path(self, name: str) -> Path:
        """``<root>/attempt-<n>/<name>``: an attempt's file under the artifact's own name."""
        folder = self.root / f"attempt-{self.next_number()}"
        folder.mkdir()
        return folder / name

    @staticmethod
    def publish(*pairs: tuple[Path, Path]) -> None:
        """Each ``(staged, final)``: the staged file becomes the artifact."""
        for src, dst in pairs:
            os.replace(src, dst)


# ----------------------------------------------------------------------------- the climb
def run_ladder(first: Attempt, build: Callable[[Attempt], Built], *, tolerance_pts: float, enabled: bool,
               stages: Iterable[Callable[[Attempt], list[Attempt]]], stage_names: Iterable[str],
               budget_s: float = FALLBACK_BUDGET_S) -> tuple[Built, list[Built], dict | None]:
    """Build ``first``; where ``enabled`` (trained weights and the runtime's own conditions) and
    it is beyond the tolerance, climb ``stages``. Returns ``(kept, every build in order,
    fallback block or None)``."""
    b = build(first)
    if not enabled or b.within(tolerance_pts):
        return b, [b], None
    chosen, builds, why = climb(b, build, lambda x: x.within(tolerance_pts), lambda x: x.drop_pts, stages,
                                budget_s=budget_s)
    return chosen, builds, {"why": why, "stages": list(stage_names)}


def attempt_row(b: Built, first: Built, columns: Callable[[Built, Built], dict] | None = None) -> dict:
    """One attempt as recorded: its settings, what it cost in int8 MAC share and what it bought
    back in accuracy against the first build, plus the runtime's ``columns(b, first)``."""
    row = {"label": b.attempt.label, "stage": b.attempt.stage, "excluded": list(b.attempt.excluded),
           **{k: b.retention.get(k) for k in ("accuracy", "accuracy_delta", "top1_agreement")},
           "int8_mac_share": b.census.get("int8_mac_share"),
           "drop_pts": round(b.drop_pts, 4), "bought_back_pts": round(first.drop_pts - b.drop_pts, 4)}
    if columns is not None:
        row.update(columns(b, first))
    return row


def record_fallback(rec: dict, chosen: Built, builds: list[Built], fallback: dict | None,
                    columns: Callable[[Built, Built], dict] | None = None) -> None:
    """``attempts`` and ``fallback`` of a record whose build needed more than one attempt."""
    if len(builds) < 2:
        return
    rec["attempts"] = [attempt_row(b, builds[0], columns) for b in builds]
    rec["fallback"] = {**(fallback or {}), "chosen": chosen.attempt.label, "n_attempts": len(builds),
                       "selection": SELECTION}


def record_kept(rec: dict, chosen: Built, builds: list[Built], fallback: dict | None, *, judged: bool,
                tolerance_pts: float, columns: Callable[[Built, Built], dict] | None = None) -> None:
    """The kept build's fields in a record whose build returns everything in ``census`` / ``extra`` /
    ``retention`` (PT2E, ExecuTorch): what it is and ran, its retention (redacted on random weights,
    :func:`shown_stats`), the attempts table, and the verdict: ``ok`` with :data:`RANDOM_NOTE` on
    random weights, else :func:`tolerance_status` (``failure`` where it fails)."""
    result = {**chosen.census, **chosen.extra, **chosen.retention}
    result["retention"] = shown_stats(result.pop("stats", None), judged)   # one copy, redacted
    rec.update({k: v for k, v in result.items() if k != "n_samples"})
    record_fallback(rec, chosen, builds, fallback, columns)
    if not judged:   # random weights: no accuracy is meaningful, agreement and cosine stay
        rec.update(status="ok", accuracy_note=RANDOM_NOTE, accuracy=None, f1=None, accuracy_delta=None)
        for a in rec.get("attempts", []):
            a.update(accuracy=None, accuracy_delta=None)
    else:
        rec["status"], failure = tolerance_status(result["retention"], tolerance_pts, kept_suffix(result["excluded"]))
        if failure:
            rec["failure"] = failure


def record_failure(rec: dict, exc: BaseException, final: Path, error: str | None = None) -> None:
    """A variant that raised (called in the ``except`` block; a storage error is re-raised by the
    caller, it stops the export): ``status: "failed"`` with ``error`` (default: the exception's
    type and text), the traceback, and the file's sha256 and size where one was written."""
    rec["status"] = "failed"
    rec["error"] = f"{type(exc).__name__}: {exc}" if error is None else error
    rec["traceback"] = traceback.format_exc(limit=6)
    if final.exists():
        rec["sha256"], rec["bytes"] = sha256_file(final), final.stat().st_size


__all__ = ["RANDOM_NOTE", "Built", "Staging", "attempt_row", "kept_suffix", "passes", "record_failure",
           "record_fallback", "record_kept", "run_ladder", "shown_stats", "tolerance_status"]
