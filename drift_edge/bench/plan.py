"""What a bench (or profile) will run, decided before any worker starts: the thread counts, runtimes
and precisions asked for, the runtimes this host can run, and the interleaved order of rounds."""
from __future__ import annotations

import importlib
import os

from ..backends import check_threads
from ..errors import BadInput


def parse_threads(text) -> list[int]:
    """``"1,2,4"`` -> [1, 2, 4]; 0, negatives, non-integers or an empty list raise BadInput."""
    if isinstance(text, (list, tuple)):
        items = [str(t) for t in text]
    else:
        items = [t.strip() for t in str(text if text is not None else "").split(",")]
    if not items or any(t == "" for t in items):
        raise BadInput(f"--threads {text!r}: give positive integers separated by commas, e.g. 1,2,4")
    out = []
    for t in items:
        try:
            v = int(t)
        except ValueError:
            raise BadInput(f"--threads: {t!r} is not an integer; give e.g. 1,2,4") from None
        if v < 1:
            raise BadInput(f"--threads: {v} is not a positive thread count; give e.g. 1,2,4")
        check_threads(v, "--threads")
        if v not in out:
            out.append(v)
    return out


def default_threads() -> list[int]:
    return [2] if os.environ.get("CI") else [1, 2]


def parse_choice(text, valid, flag: str) -> list[str]:
    if text is None:
        return list(valid)
    items = text if isinstance(text, (list, tuple)) else [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise BadInput(f"{flag}: empty; valid: {', '.join(valid)}")
    if "all" in items:
        return list(valid)
    for t in items:
        if t not in valid:
            raise BadInput(f"{flag}: unknown {t!r}; valid: {', '.join(valid)}")
    return list(dict.fromkeys(items))


def plan_rounds(jobs: list, rounds: int) -> list[list]:
    """Round r runs every job once; the order is rotated by r * len / rounds so that no
    variant always runs first (or last) while the machine drifts."""
    n = len(jobs)
    out = []
    for r in range(rounds):
        off = (r * n) // rounds if n else 0
        out.append(jobs[off:] + jobs[:off])
    return out


def unavailable(runtimes) -> dict[str, str]:
    """Why each of ``runtimes`` that cannot run here cannot, by runtime: its backend's availability
    probe (``catalog.BackendInfo.availability``, ``(ok, why)``, never raising, cached per process),
    asked in the parent before any worker starts. Runtimes without a probe come with drift-edge's
    own dependencies; a worker still reports any that will not load."""
    from .. import catalog
    out = {}
    for rt in dict.fromkeys(runtimes):
        info = catalog.info(rt)
        if info is None or info.availability is None:
            continue
        module, fn = info.availability.split(":")
        ok, why = getattr(importlib.import_module(module), fn)()
        if not ok:
            out[rt] = why
    return out


def runnable(jobs: list, skipped: list, *, named: set, log, verb: str = "bench") -> tuple[list, list]:
    """``jobs`` whose runtime can run here, before any worker starts. A runtime that cannot is
    refused (BadInput) where ``--runtime`` named it (``named``) or nothing else is left to time;
    else its variants join ``skipped`` (status ``skipped``, the probe's reason) and the others are
    timed."""
    missing = unavailable(v.runtime for v, _ in jobs)
    if not missing:
        return jobs, skipped
    if named & set(missing) or all(v.runtime in missing for v, _ in jobs):
        raise BadInput(f"cannot {verb} " + "; ".join(f"{rt} on this host: {why}" for rt, why in missing.items())
                       + f"; or leave {', '.join(missing)} out of --runtime (nothing was measured)")
    for rt, why in missing.items():
        log(f"warning: {rt} variants are not {'timed' if verb == 'bench' else verb + 'd'}: {why}")
    gone = {v.key: v for v, _ in jobs if v.runtime in missing}
    for v in gone.values():
        skipped = skipped + [{"arch": v.arch, "runtime": v.runtime, "precision": v.precision,
                              "path": None if v.path is None else str(v.path), "status": "skipped",
                              "reason": missing[v.runtime], "error": None}]
    return [(v, t) for v, t in jobs if v.key not in gone], skipped
