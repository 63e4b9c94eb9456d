"""What a ``drift-edge profile`` document must hold for the report to read it: one line per
problem (empty when valid). Written by :func:`drift_edge.profile.run_profile`.

Every field the report reads (:mod:`drift_edge.report.why_int8`, the tables and sentences of
:mod:`drift_edge.profile.tables`) is checked here, before any work: its type; times (``*_ms``)
finite and >= 0; speed-ups > 0; shares in [0, 1]; counts non-negative integers; the fields a
sentence needs wherever the field that asks for the sentence is set. No list is longer than any
profile writes (``MAX_*`` below): a profile has one comparison per architecture, runtime, int8
precision and thread count, and a model about a dozen layer groups.
"""
from __future__ import annotations

from reprlib import repr as _short

from ..bench.schema import host_problems       # the one check of a host block (cpu_model, cores, isa...)
from ..hostinfo import MAX_THREADS
from ..records import is_finite_number, is_int
from .run import KIND, MAX_RUNS, SCHEMA_VERSION

#: the most entries a document may hold (far more than ``drift-edge profile`` writes: 4
#: architectures x 4 profiled runtimes x 4 precisions x 8 thread counts is 512 profiles and 256
#: comparisons; the paper's models have 8 to 14 layer groups); a longer list is refused
MAX_PROFILES = 1024
MAX_COMPARISONS = 256                 # also ``across`` and ``sqnr`` entries
MAX_GROUPS = 64                       # layer groups of one comparison, and distinct names in the document
MAX_GROUP_ROWS = 8192                 # layer-group rows of all comparisons together (and of all ``across``)
MAX_RUNTIMES = 32                     # runtimes of one runtime-by-runtime comparison
MAX_NODES = 100_000                   # node rows of one profile
MAX_SKIPPED = 4096
#: problems listed before the check stops (the report names the first)
MAX_ERRORS = 20


def _ms(v) -> bool:
    return is_finite_number(v) and v >= 0


def _all(kind, v) -> bool:
    return all(_KINDS[kind][0](x) for x in v)


#: kind -> (test, what it must be); a kind ending in ``?`` may also be null
_KINDS = {
    "str": (lambda v: isinstance(v, str), "a string"),
    "obj": (lambda v: isinstance(v, dict), "an object"),
    "list": (lambda v: isinstance(v, list), "a list"),
    "int": (lambda v: is_int(v) and v >= 0, "a non-negative integer"),
    "threads": (lambda v: is_int(v) and 1 <= v <= MAX_THREADS, f"a thread count in 1..{MAX_THREADS}"),
    "runs": (lambda v: is_int(v) and 1 <= v <= MAX_RUNS, f"an integer in 1..{MAX_RUNS}"),
    "ms": (_ms, "a finite time >= 0 (ms)"),
    "rate": (_ms, "a finite number >= 0"),
    "num": (is_finite_number, "a finite number"),
    "pos": (lambda v: is_finite_number(v) and v > 0, "a finite number > 0"),
    "frac": (lambda v: is_finite_number(v) and 0 <= v <= 1, "a fraction in [0, 1]"),
    "strs": (lambda v: isinstance(v, list) and _all("str", v), "a list of strings"),
    "counts": (lambda v: isinstance(v, dict) and _all("int", v.values()), "an object of non-negative integers"),
    "notes": (lambda v: isinstance(v, dict) and _all("str?", v.values()), "an object of strings"),
}
_KINDS.update({k + "?": (lambda v, t=t: v is None or t(v), f"{what} or null") for k, (t, what) in list(_KINDS.items())})

# what the report reads of each entry: (key -> kind of the keys it must hold, key -> kind of the
# keys it may lack: read with ``.get``, not read by the report, or written only by newer versions)
_PROFILE = ({"arch": "str", "runtime": "str", "precision": "str", "threads": "threads", "groups": "obj",
             "rows": "list"}, {"weights": "str?", "latency_note": "str?"})
_COMPARISON = ({"arch": "str", "runtime": "str", "threads": "threads", "int8_precision": "str", "groups": "list",
                "fp32_ms": "ms", "int8_ms": "ms", "speedup": "pos"},
               {"bench_speedup": "pos?", "latency_note": "str?", "peak_fp32_gflops_per_s": "rate?",
                "peak_int8_gflops_per_s": "rate?", "peak_allowed_speedup": "rate?", "peak_sources": "notes?",
                "top_int8": "strs?", "gap_groups": "list?", "float_layers": "list?", "sqnr_samples": "int?"})
_GROUP = ({"group": "str", "fp32_ms": "ms", "int8_ms": "ms", "speedup": "rate?", "int8_share": "frac?",
           "int8_precisions": "counts?", "int8_kernels": "counts?", "int8_peak_fraction": "rate?", "sqnr_db": "num?",
           "flags": "strs"},
          {"fp32_kernels": "counts?", "reorder_ms": "ms", "qdq_ms": "ms", "float_compute": "strs", "macs": "int",
           "int8_gflops_per_s": "rate?", "peak_floor_ms": "ms?", "excess_ms": "num?"})
_GAP = ({"group": "str", "excess_ms": "ms", "share_of_gap": "frac?"}, {})
_FLOAT = ({"group": "str", "layers": "strs", "int8_ms": "ms"}, {})
_ACROSS = ({"arch": "str", "precision": "str", "threads": "threads", "fastest": "str", "runtimes": "strs",
            "groups": "list", "slower": "list"},
           {"fastest_bench_p50_ms": "ms?", "latency_notes": "notes", "peak_gflops_per_s": "rate?"})
_ACROSS_GROUP = ({"group": "str", "ms": "obj", "peak_fraction": "obj"}, {"excess_ms": "obj"})
_SLOWER = ({"runtime": "str", "groups": "list", "compute_ms": "ms", "fastest_compute_ms": "ms"},
           {"bench_p50_ms": "ms?", "vs_fastest": "pos?",
            "node_sum_ms": "ms?", "compute_gflops_per_s": "rate?", "fastest_compute_gflops_per_s": "rate?"})
_SLOWER_GROUP = ({"group": "str", "excess_ms": "ms", "share": "frac?"}, {})
_SKIPPED = ({"arch": "str", "runtime": "str", "precision": "str", "reason": "str?"}, {})
_SQNR = ({}, {"error": "str?"})
_SETTINGS = ({"preset": "str"}, {"runs": "runs?"})


def _fields(obj, spec: tuple[dict, dict], where: str) -> list[str]:
    """The problems of ``obj`` against ``spec`` (its required keys, its optional keys)."""
    if not isinstance(obj, dict):
        return [f"{where} is not an object"]
    out = []
    required, optional = spec
    for k, kind in (*required.items(), *optional.items()):
        if k not in obj:
            if k in required:
                out.append(f"{where}.{k} is missing or not {_KINDS[kind][1]}")
        elif not _KINDS[kind][0](obj[k]):
            out.append(f"{where}.{k} must be {_KINDS[kind][1]}, got {_short(obj[k])}")
    return out


def _entries(obj, key: str, spec: tuple, where: str, limit: int) -> tuple[list[str], list[dict]]:
    """The problems of ``obj[key]``'s entries (a list, at most ``limit`` long, checked against
    ``spec``) and those entries that are objects."""
    items = obj.get(key) if isinstance(obj, dict) else None
    if not isinstance(items, list):
        return [], []
    if len(items) > limit:
        return [f"{where}.{key} has {len(items)} entries, more than the {limit} any drift-edge profile writes"], []
    errs = []
    for j, x in enumerate(items):
        errs += _fields(x, spec, f"{where}.{key}[{j}]")
    return errs, [x for x in items if isinstance(x, dict)]


def _comparison(c, where: str) -> list[str]:
    errs = _fields(c, _COMPARISON, where)
    if not isinstance(c, dict):
        return errs
    for key, spec in (("groups", _GROUP), ("gap_groups", _GAP), ("float_layers", _FLOAT)):
        errs += _entries(c, key, spec, where, MAX_GROUPS)[0]
    if c.get("peak_allowed_speedup") and not (_ms(c.get("peak_int8_gflops_per_s"))
                                              and _ms(c.get("peak_fp32_gflops_per_s"))):
        errs.append(f"{where}: peak_allowed_speedup is set without peak_int8_gflops_per_s and peak_fp32_gflops_per_s")
    return errs


def _across(a, where: str) -> list[str]:
    errs = _fields(a, _ACROSS, where)
    if not isinstance(a, dict):
        return errs
    runtimes = a.get("runtimes") if isinstance(a.get("runtimes"), list) else []
    if len(runtimes) > MAX_RUNTIMES:
        return errs + [f"{where}.runtimes has {len(runtimes)} entries, more than {MAX_RUNTIMES}"]
    known = set(x for x in runtimes if isinstance(x, str))
    e, groups = _entries(a, "groups", _ACROSS_GROUP, where, MAX_GROUPS)
    errs += e
    for j, g in enumerate(groups):
        for key, kind in (("ms", "ms"), ("peak_fraction", "rate?"), ("excess_ms", "num")):
            per = g.get(key)
            if isinstance(per, dict) and not (set(per) <= known and _all(kind, per.values())):
                errs.append(f"{where}.groups[{j}].{key} must map runtimes of {where}.runtimes to "
                            f"{_KINDS[kind][1]} (got {_short(per)})")
    e, slower = _entries(a, "slower", _SLOWER, where, MAX_RUNTIMES)
    errs += e
    for j, s in enumerate(slower):
        errs += _entries(s, "groups", _SLOWER_GROUP, f"{where}.slower[{j}]", MAX_GROUPS)[0]
        if s.get("vs_fastest") and not (_ms(s.get("bench_p50_ms")) and _ms(a.get("fastest_bench_p50_ms"))):
            errs.append(f"{where}.slower[{j}]: vs_fastest is set without bench_p50_ms and "
                        f"{where}.fastest_bench_p50_ms")
    return errs


def _group_counts(entries: list, where: str) -> list[str]:
    """Bounds on the layer-group rows of all ``entries`` together: the report plots and tabulates
    each one, the plot stacks every distinct name."""
    groups = [g for x in entries if isinstance(x, dict) and isinstance(x.get("groups"), list) for g in x["groups"]]
    if len(groups) > MAX_GROUP_ROWS:
        return [f"{where} hold {len(groups)} layer-group rows together, more than {MAX_GROUP_ROWS}"]
    names = {g["group"] for g in groups if isinstance(g, dict) and isinstance(g.get("group"), str)}
    if len(names) > MAX_GROUPS:
        return [f"{where} name {len(names)} distinct layer groups, more than {MAX_GROUPS}"]
    return []


def validate_profile(doc) -> list[str]:
    """Problems with a profile document (module docstring), each one line naming the field; at
    most about :data:`MAX_ERRORS`; empty when the report can read it."""
    if not isinstance(doc, dict):
        return ["not a JSON object"]
    if doc.get("kind") != KIND:
        return [f"kind is {_short(doc.get('kind'))}, not {KIND!r} (not a drift-edge profile)"]
    if doc.get("schema_version") != SCHEMA_VERSION or isinstance(doc.get("schema_version"), bool):
        return [f"schema_version {_short(doc.get('schema_version'))} is not {SCHEMA_VERSION}"]
    errs = []
    for key, t in (("host", dict), ("settings", dict), ("profiles", list), ("comparisons", list)):
        if not isinstance(doc.get(key), t):
            errs.append(f"{key} is missing or not a {t.__name__}")
    for key in ("across", "skipped"):             # across: absent in profiles written before it existed
        if key in doc and not isinstance(doc[key], list):
            errs.append(f"{key} is not a list")
    if doc.get("sqnr") is not None and not isinstance(doc["sqnr"], dict):
        errs.append("sqnr is not an object")
    if errs:
        return errs
    errs += host_problems(doc["host"], "host", complete=False)
    errs += _fields(doc["settings"], _SETTINGS, "settings")
    for key, limit in (("profiles", MAX_PROFILES), ("comparisons", MAX_COMPARISONS), ("across", MAX_COMPARISONS),
                       ("skipped", MAX_SKIPPED)):
        if len(doc.get(key, [])) > limit:
            return errs + [f"{key} has {len(doc[key])} entries, more than the {limit} any drift-edge profile writes"]
    sqnr = doc.get("sqnr") or {}
    if len(sqnr) > MAX_COMPARISONS:
        return errs + [f"sqnr has {len(doc['sqnr'])} entries, more than {MAX_COMPARISONS}"]
    errs += _group_counts(doc["comparisons"], "comparisons") + _group_counts(doc.get("across", []), "across")
    for i, p in enumerate(doc["profiles"]):
        errs += _fields(p, _PROFILE, f"profiles[{i}]")
        if isinstance(p, dict) and isinstance(p.get("rows"), list) and len(p["rows"]) > MAX_NODES:
            errs.append(f"profiles[{i}].rows has {len(p['rows'])} node rows, more than {MAX_NODES}")
        if isinstance(p, dict) and isinstance(p.get("groups"), dict) and len(p["groups"]) > MAX_GROUPS:
            errs.append(f"profiles[{i}].groups has {len(p['groups'])} layer groups, more than {MAX_GROUPS}")
        if len(errs) > MAX_ERRORS:
            return errs
    for key, check in (("comparisons", _comparison), ("across", _across)):
        for i, c in enumerate(doc.get(key, [])):
            errs += check(c, f"{key}[{i}]")
            if len(errs) > MAX_ERRORS:
                return errs
    for i, s in enumerate(doc.get("skipped", [])):
        errs += _fields(s, _SKIPPED, f"skipped[{i}]")
    for k, s in sqnr.items():
        errs += _fields(s, _SQNR, f"sqnr[{_short(k)}]")
    return errs
