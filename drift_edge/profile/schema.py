"""What a ``drift-edge profile`` document must hold for the report to read it: one line per
problem (empty when valid). Written by :func:`drift_edge.profile.run_profile`."""
from __future__ import annotations

from .run import KIND, SCHEMA_VERSION

_NUM = (int, float)
_PROFILE = {"arch": str, "runtime": str, "precision": str, "threads": int, "groups": dict, "rows": list}
_COMPARISON = {"arch": str, "runtime": str, "threads": int, "int8_precision": str, "groups": list,
               "fp32_ms": _NUM, "int8_ms": _NUM}
_GROUP = {"group": str, "fp32_ms": _NUM, "int8_ms": _NUM}
_ACROSS = {"arch": str, "precision": str, "threads": int, "fastest": str, "runtimes": list, "groups": list,
           "slower": list}
_ACROSS_GROUP = {"group": str, "ms": dict, "peak_fraction": dict}


def _fields(obj, spec: dict, where: str) -> list[str]:
    if not isinstance(obj, dict):
        return [f"{where} is not an object"]
    out = []
    for k, t in spec.items():
        v = obj.get(k)
        if isinstance(v, bool) or not isinstance(v, t):
            out.append(f"{where}.{k} is missing or not a {getattr(t, '__name__', 'number')}")
    return out


def validate_profile(doc) -> list[str]:
    if not isinstance(doc, dict):
        return ["not a JSON object"]
    if doc.get("kind") != KIND:
        return [f"kind is {doc.get('kind')!r}, not {KIND!r} (not a drift-edge profile)"]
    if doc.get("schema_version") != SCHEMA_VERSION:
        return [f"schema_version {doc.get('schema_version')!r} is not {SCHEMA_VERSION}"]
    errs = []
    for key, t in (("host", dict), ("settings", dict), ("profiles", list), ("comparisons", list)):
        if not isinstance(doc.get(key), t):
            errs.append(f"{key} is missing or not a {t.__name__}")
    if errs:
        return errs
    if not isinstance(doc["settings"].get("preset"), str):
        errs.append("settings.preset is missing")
    for i, p in enumerate(doc["profiles"]):
        errs += _fields(p, _PROFILE, f"profiles[{i}]")
    for i, c in enumerate(doc["comparisons"]):
        errs += _fields(c, _COMPARISON, f"comparisons[{i}]")
        for j, g in enumerate(c.get("groups") or [] if isinstance(c, dict) else []):
            errs += _fields(g, _GROUP, f"comparisons[{i}].groups[{j}]")
    across = doc.get("across", [])          # absent in profiles written before it existed
    if not isinstance(across, list):
        return errs + ["across is not a list"]
    for i, a in enumerate(across):
        errs += _fields(a, _ACROSS, f"across[{i}]")
        for j, g in enumerate(a.get("groups") or [] if isinstance(a, dict) else []):
            errs += _fields(g, _ACROSS_GROUP, f"across[{i}].groups[{j}]")
    return errs
