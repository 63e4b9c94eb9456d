"""A breach is re-measured before it fails: only the variants involved (and their references),
``measure.remeasure_rounds`` more rounds, folded into the results so the median runs over all."""
from __future__ import annotations

from typing import Callable

from ..profiles import Profile
from ..records import Verdict
from ..bench.schema import BenchRecord
from .verdicts import FAIL, PASS, evaluate

def breached_keys(verdicts: list[Verdict]) -> set[tuple]:
    """(arch, runtime, precision, threads) to re-measure: the breached latency variants and their
    references (the GEMM reference is re-run with them anyway)."""
    keys = set()
    for v in verdicts:
        if v.verdict != FAIL or v.kind in ("accuracy", "coverage"):   # not a timing: nothing to re-measure
            continue
        keys.add((v.arch, *v.runtime_precision, v.threads))
        if v.reference and v.reference != "gemm":
            keys.add((v.arch, *v.reference.split(":"), v.threads))
    return keys


def merge(doc: dict, new: dict) -> dict:
    """Fold re-measured records into ``doc``: rounds are appended, so the median runs over all."""
    idx = {BenchRecord.from_dict(r).key: r for r in doc.get("results", [])}    # the file's own entries, by key
    for r in new.get("results", []):
        old = idx.get(BenchRecord.from_dict(r).key)
        if old is None:
            doc["results"].append(r)
            continue
        rounds50 = (old.get("round_p50_ms") or []) + (r.get("round_p50_ms") or [])
        rounds90 = (old.get("round_p90_ms") or []) + (r.get("round_p90_ms") or [])
        old.update({kk: vv for kk, vv in r.items() if kk not in ("round_p50_ms", "round_p90_ms")})
        old["round_p50_ms"], old["round_p90_ms"] = rounds50, rounds90
        old["rounds"] = len(rounds50)
        old["remeasured"] = True
    host, nh = doc.setdefault("host", {}), new.get("host", {})
    for key in ("gemm_unit_ms", "gemm_gflops"):
        cur = dict(host.get(key) or {})
        for t, val in (nh.get(key) or {}).items():
            better = min if key == "gemm_unit_ms" else max
            cur[t] = better(cur[t], val) if t in cur else val
        host[key] = cur
    if nh.get("loadavg_after"):
        host["loadavg_after"] = nh["loadavg_after"]
    return doc


def check(profile: Profile, doc: dict, remeasure: Callable[[set], dict] | None = None, log=None) -> tuple[list, dict]:
    """Evaluate; re-measure breaches through ``remeasure(keys) -> results doc`` if given. Every
    variant involved in a breach is re-measured once before the breach can fail: a re-measured
    reference can move a budget it was not breaching at first (its other ratios), so a second pass
    re-measures the variants such a new breach involves that were not re-measured yet."""
    verdicts = evaluate(profile, doc)
    if remeasure is None:
        return verdicts, doc
    failed_once: set = set()
    done: set = set()
    for _ in range(2):
        keys = breached_keys(verdicts) - done
        if not keys:
            break
        if log:
            log(f"{len(keys)} variant(s) breached or involved in a breach; re-measuring them before failing: "
                + ", ".join(f"{a} {rt}:{pr} @{t}" for a, rt, pr, t in sorted(keys)))
        failed_once |= {v.key for v in verdicts if v.verdict == FAIL}
        doc = merge(doc, remeasure(keys))
        done |= keys
        verdicts = evaluate(profile, doc)
    out = []
    for v in verdicts:
        if v.key in failed_once:
            v = v.updated(remeasured=True)
            if v.verdict == PASS:
                v = v.updated(note="breached in the first rounds, held on re-measure (median over all rounds)")
        out.append(v)
    return out, doc
