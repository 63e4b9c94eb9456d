"""``check --calibrate``: a profile whose absolute budgets are this host's medians times (1 + margin)."""
from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path

from ..errors import BadInput
from ..profiles import Profile
from .verdicts import records, round_metric

def calibrate(profile: Profile, doc: dict, margin: float) -> dict:
    """A new profile dict: the source profile with its absolute budgets replaced by measured
    values (median over rounds) times (1 + margin); relative and accuracy budgets kept."""
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and 0 <= margin < 10):
        raise BadInput(f"--margin must be in [0, 10), got {margin}")
    raw = {k: v for k, v in profile.raw.items() if k not in ("budgets", "calibration")}
    kept = [b for b in profile.raw.get("budgets", []) if b.get("kind") != "absolute"]
    host = doc.get("host", {})
    cpu = host.get("cpu_model", "?")
    today = _dt.date.today().isoformat()
    new = []
    for r in records(doc):
        if (r.runtime, r.precision) not in profile.variants or r.p50_ms is None:
            continue
        p50, p90 = round_metric(r, "p50"), round_metric(r, "p90")
        new.append({"kind": "absolute", "name": f"calibrated {r.arch} {r.runtime}:{r.precision} @{r.threads}",
                    "arch": r.arch, "variant": f"{r.runtime}:{r.precision}", "threads": r.threads,
                    "p50_ms": round(p50 * (1 + margin), 4), "p90_ms": round(p90 * (1 + margin), 4),
                    "source": "calibrated",
                    "note": f"measured p50 {p50:.4f} ms, p90 {p90:.4f} ms on {cpu}, {today}, margin {margin:g}"})
    raw["calibrate_on_device"] = False
    raw["calibration"] = {"date": today, "cpu_model": cpu, "margin": margin,
                          "cores_usable": host.get("cores_usable", host.get("cores_logical")),
                          "mode": doc.get("settings", {}).get("mode"), "rounds": doc.get("settings", {}).get("rounds"),
                          "note": "absolute budgets = measured median over rounds x (1 + margin)"}
    raw["budgets"] = kept + new
    return raw


def write_profile(raw: dict, out: Path, header: str = "") -> Path:
    import tomli_w

    from ..fileio import atomic_write_text
    from ..profiles import parse_profile
    parse_profile(raw, out)  # never write a profile that would not load
    text = tomli_w.dumps(_drop_none(raw))
    return atomic_write_text(out, header + text)


def _drop_none(obj):
    """TOML has no null: leave unset fields out."""
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj if v is not None]
    return obj
