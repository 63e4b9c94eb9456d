"""Device profiles (``profiles/*.toml``): what to measure and the budgets it must hold.

A profile is validated on load; every problem raises :class:`BadInput` (exit 2) naming the file
and the field (``budgets[2].max_ratio``). Format: docs/budgets.md, "Profiles (`profiles/*.toml`)".

The built-in profiles are package data (``drift_edge/profile_data/*.toml``; the repository's
``profiles/`` is a link to that folder), so ``--profile ci`` works from any folder and in any
install. A name is looked up in ``./profiles/`` first (a user's own profiles), then there.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .bench.schema import PRECISIONS
from .catalog import info as backend_info
from .catalog import runtimes
from .bench.stats import PRESETS as MODES
from .errors import BadInput
from .hostinfo import MAX_THREADS

PROFILE_DIR = Path(__file__).resolve().parent / "profile_data"
MAX_BATCH = 65536
MEASURE_INT_MAX = {"rounds": 1000, "remeasure_rounds": 1000, "gemm_n": 16384, "warmup_runs": 10 ** 6,
                   "min_runs": 10 ** 7}
MEASURE_S_MAX = 24 * 3600.0
KINDS = ("absolute", "relative", "accuracy", "coverage")
#: what a relative budget compares: the median over rounds of the round p50 or p90, or ``best``,
#: the lowest round p50 (each round a fresh process; noise only adds time, so on a noisy machine
#: the best of the rounds is the least disturbed estimate of a variant)
RELATIVE_METRICS = ("p50", "p90", "best")
TOP_KEYS = {"name", "description", "preset", "threads", "batch", "archs", "variants", "measure", "budgets",
            "calibrate_on_device", "hardware", "calibration", "host_class", "allow_unjudged_latency"}
MEASURE_KEYS = {"mode", "rounds", "remeasure_rounds", "spin", "pin", "gemm_n", "noisy_cv",
                "warmup_runs", "warmup_s", "max_warmup_s", "min_runs", "min_s", "max_s"}
BUDGET_KEYS = {
    "absolute": {"kind", "name", "arch", "variant", "threads", "p50_ms", "p90_ms", "source", "note", "published_ms"},
    "relative": {"kind", "name", "arch", "variant", "threads", "metric", "reference", "max_ratio", "note"},
    "accuracy": {"kind", "name", "arch", "variant", "max_drop_pts", "note"},
    # what of the graph really runs in int8, from the export (no timing): catches a fall-back to float kernels
    "coverage": {"kind", "name", "arch", "variant", "min_int8_mac_share", "max_float_convs", "note"},
}
for _keys in BUDGET_KEYS.values():   # every budget may say which host classes it holds for
    _keys.add("host_class")


@dataclass
class Budget:
    index: int
    kind: str
    variants: list[tuple[str, str]]
    archs: list[str]
    threads: list[int]
    name: str = ""
    p50_ms: float | None = None
    p90_ms: float | None = None
    metric: str = "p50"
    reference: str | None = None            # "runtime:precision" or "gemm"
    max_ratio: float | None = None
    max_drop_pts: float | None = None
    min_int8_mac_share: float | None = None
    max_float_convs: int | None = None
    source: str | None = None
    note: str | None = None
    #: the host classes (drift_edge.hostinfo.HOST_CLASSES) this budget holds for; None = every class
    host_classes: tuple[str, ...] | None = None

    @property
    def label(self) -> str:
        return self.name or f"budgets[{self.index}]"

    def holds_for(self, host_class: str) -> bool:
        return self.host_classes is None or host_class in self.host_classes


@dataclass
class Profile:
    name: str
    path: Path
    preset: str
    threads: list[int]
    batch: int
    archs: list[str]
    variants: list[tuple[str, str]]
    budgets: list[Budget]
    measure: dict = field(default_factory=dict)
    description: str = ""
    calibrate_on_device: bool = False
    raw: dict = field(default_factory=dict)
    #: the host class the profile targets (a device profile's CPU); None when it names none
    host_class: str | None = None
    #: a check that judged none of the latency budgets passes only where the profile says so on
    #: purpose (drift_edge.check.unjudged_latency); by default it exits 1
    allow_unjudged_latency: bool = False

    @property
    def runtimes(self) -> list[str]:
        return list(dict.fromkeys(r for r, _ in self.variants))

    @property
    def precisions(self) -> list[str]:
        return list(dict.fromkeys(p for _, p in self.variants))


def resolve_profile_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file() or "/" in str(name_or_path):
        if p.exists() and not p.is_file():
            raise BadInput(f"profile {p} is not a regular file (a folder, FIFO, device or socket); give a profile TOML")
        if not p.is_file():
            raise BadInput(f"profile {p} does not exist")
        return p
    for d in (Path("profiles"), PROFILE_DIR):
        cand = d / f"{name_or_path}.toml"
        if cand.is_file():
            return cand
    known = sorted({q.stem for d in (Path("profiles"), PROFILE_DIR) if d.is_dir() for q in d.glob("*.toml")})
    raise BadInput(f"no profile named {name_or_path!r}; known: {', '.join(known) or 'none'} (or give a path)")


def load_profile(name_or_path: str) -> Profile:
    from .fileio import check_depth, read_text_file
    path = resolve_profile_path(name_or_path)
    text = read_text_file(path, "profile", max_bytes=1 << 20)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BadInput(f"profile {path}: not valid TOML ({e})") from None
    except RecursionError:
        raise BadInput(f"profile {path}: nests too deeply to read; not a drift-edge profile") from None
    check_depth(raw, f"profile {path}")
    return parse_profile(raw, path)


def _err(path, field_, msg):
    return BadInput(f"profile {path}: {field_} {msg}")


def _posnum(v, path, f, allow_zero=False, hi=None):
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0
            or (v == 0 and not allow_zero)):
        raise _err(path, f, f"must be a finite {'non-negative' if allow_zero else 'positive'} number, got {v!r}")
    if hi is not None and v > hi:
        raise _err(path, f, f"must be at most {hi:g}, got {v!r}")
    return float(v)


def _text(v, path, f):
    if v is not None and not isinstance(v, str):
        raise _err(path, f, f"must be a string, got {v!r}")
    return v


def _threads(v, path, f) -> list[int]:
    items = v if isinstance(v, list) else [v]
    if not items:
        raise _err(path, f, "must not be empty")
    for t in items:
        if isinstance(t, bool) or not isinstance(t, int) or not 1 <= t <= MAX_THREADS:
            raise _err(path, f, f"must be positive integers up to {MAX_THREADS}, got {t!r}")
    return list(dict.fromkeys(items))


def _host_classes(v, path, f) -> tuple[str, ...]:
    from .hostinfo import HOST_CLASSES
    items = v if isinstance(v, list) else [v]
    if not items:
        raise _err(path, f, f"must name at least one host class ({', '.join(HOST_CLASSES)})")
    for c in items:
        if not isinstance(c, str) or c not in HOST_CLASSES:
            raise _err(path, f, f"{c!r} is not a host class; known: {', '.join(HOST_CLASSES)}")
    return tuple(dict.fromkeys(items))


def _variant(v, path, f) -> tuple[str, str]:
    if not isinstance(v, str) or v.count(":") != 1:
        raise _err(path, f, f"must be 'runtime:precision' (e.g. onnxruntime:int8-static), got {v!r}")
    rt, pr = v.split(":")
    if backend_info(rt) is None:
        raise _err(path, f, f"runtime {rt!r} is not one of {', '.join(runtimes())}")
    if pr not in PRECISIONS:
        raise _err(path, f, f"precision {pr!r} is not one of {', '.join(PRECISIONS)}")
    if rt == "torch" and pr != "fp32":
        raise _err(path, f, f"eager torch is benchmarked in fp32 only, got {v!r}")
    return rt, pr


def parse_profile(raw: dict, path="<profile>") -> Profile:
    from .models import list_models, list_presets
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise _err(path, unknown[0], f"is not a profile field (known: {', '.join(sorted(TOP_KEYS))})")
    for req in ("preset", "threads", "variants", "budgets"):
        if req not in raw:
            raise _err(path, req, "is missing")
    name = raw.get("name", Path(str(path)).stem)
    if not isinstance(name, str) or not name:
        raise _err(path, "name", "must be a non-empty string")
    preset = raw["preset"]
    if preset not in list_presets():
        raise _err(path, "preset", f"{preset!r} is not one of {', '.join(list_presets())}")
    threads = _threads(raw["threads"], path, "threads")
    batch = raw.get("batch", 1)
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= MAX_BATCH:
        raise _err(path, "batch", f"must be a positive integer up to {MAX_BATCH}, got {batch!r}")
    description = _text(raw.get("description", ""), path, "description")
    _text(raw.get("hardware"), path, "hardware")
    if "calibration" in raw and not isinstance(raw["calibration"], dict):
        raise _err(path, "calibration", "must be a table")
    archs = raw.get("archs", "all")
    if archs == "all":
        archs = list_models()
    if not isinstance(archs, list) or not archs:
        raise _err(path, "archs", "must be a list of architecture names or \"all\"")
    for a in archs:
        if a not in list_models():
            raise _err(path, "archs", f"{a!r} is not one of {', '.join(list_models())}")
    if not isinstance(raw["variants"], list) or not raw["variants"]:
        raise _err(path, "variants", "must be a non-empty list of 'runtime:precision'")
    variants = [_variant(v, path, f"variants[{i}]") for i, v in enumerate(raw["variants"])]
    measure = raw.get("measure", {})
    if not isinstance(measure, dict):
        raise _err(path, "measure", "must be a table")
    for k, v in measure.items():
        f = f"measure.{k}"
        if k not in MEASURE_KEYS:
            raise _err(path, f, f"is not a measurement setting (known: {', '.join(sorted(MEASURE_KEYS))})")
        if k == "mode" and (not isinstance(v, str) or v not in MODES):
            raise _err(path, f, f"must be one of {', '.join(MODES)}, got {v!r}")
        elif k == "spin" and v not in ("on", "off"):
            raise _err(path, f, f"must be \"on\" or \"off\", got {v!r}")
        elif k == "pin" and not isinstance(v, bool):
            raise _err(path, f, f"must be true or false, got {v!r}")
        elif k in MEASURE_INT_MAX:
            lo = 0 if k in ("warmup_runs", "remeasure_rounds") else 1
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= MEASURE_INT_MAX[k]:
                raise _err(path, f, f"must be an integer in {lo}..{MEASURE_INT_MAX[k]}, got {v!r}")
        elif k in ("warmup_s", "max_warmup_s", "min_s", "max_s", "noisy_cv"):
            _posnum(v, path, f, allow_zero=k != "noisy_cv", hi=MEASURE_S_MAX if k != "noisy_cv" else 100.0)
    budgets_raw = raw["budgets"]
    if not isinstance(budgets_raw, list):
        raise _err(path, "budgets", "must be an array of tables ([[budgets]])")
    if not budgets_raw:
        raise _err(path, "budgets", "is empty; a profile needs at least one [[budgets]] table (a profile "
                                    "without budgets would pass every check)")
    budgets = [_budget(i, b, path, archs, threads, variants) for i, b in enumerate(budgets_raw)]
    cal = raw.get("calibrate_on_device", False)
    if not isinstance(cal, bool):
        raise _err(path, "calibrate_on_device", f"must be true or false, got {cal!r}")
    unjudged_ok = raw.get("allow_unjudged_latency", False)
    if not isinstance(unjudged_ok, bool):
        raise _err(path, "allow_unjudged_latency", f"must be true or false, got {unjudged_ok!r}")
    target = None
    if "host_class" in raw:
        if not isinstance(raw["host_class"], str):
            raise _err(path, "host_class", f"must be one host class (a string), got {raw['host_class']!r}")
        target = _host_classes(raw["host_class"], path, "host_class")[0]
    return Profile(name=name, path=Path(str(path)), preset=preset, threads=threads, batch=batch, archs=archs,
                   variants=variants, budgets=budgets, measure=measure, description=description or "",
                   calibrate_on_device=cal, raw=raw, host_class=target,
                   allow_unjudged_latency=unjudged_ok)


def _budget(i, b, path, archs, threads, variants) -> Budget:
    f = f"budgets[{i}]"
    if not isinstance(b, dict):
        raise _err(path, f, "must be a table")
    kind = b.get("kind")
    if kind not in KINDS:
        raise _err(path, f"{f}.kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    unknown = sorted(set(b) - BUDGET_KEYS[kind])
    if unknown:
        raise _err(path, f"{f}.{unknown[0]}", f"is not a field of a {kind} budget "
                                              f"(known: {', '.join(sorted(BUDGET_KEYS[kind]))})")
    if "variant" not in b:
        raise _err(path, f"{f}.variant", "is missing")
    vs = b["variant"] if isinstance(b["variant"], list) else [b["variant"]]
    bv = [_variant(v, path, f"{f}.variant") for v in vs]
    for v in bv:
        if v not in variants:
            raise _err(path, f"{f}.variant", f"{':'.join(v)} is not in the profile's variants list")
    a = b.get("arch", "*")
    ba = archs if a in ("*", "all") else (a if isinstance(a, list) else [a])
    for x in ba:
        if x not in archs:
            raise _err(path, f"{f}.arch", f"{x!r} is not in the profile's archs")
    t = b.get("threads", "*")
    bt = threads if t == "*" else _threads(t, path, f"{f}.threads")
    for x in bt:
        if x not in threads:
            raise _err(path, f"{f}.threads", f"{x} is not in the profile's threads {threads}")
    for k in ("name", "source", "note"):
        _text(b.get(k), path, f"{f}.{k}")
    out = Budget(index=i, kind=kind, variants=bv, archs=list(ba), threads=list(bt), name=b.get("name") or "",
                 source=b.get("source"), note=b.get("note"),
                 host_classes=_host_classes(b["host_class"], path, f"{f}.host_class") if "host_class" in b else None)
    if kind == "absolute":
        if "p50_ms" not in b and "p90_ms" not in b:
            raise _err(path, f"{f}.p50_ms", "is missing (an absolute budget needs p50_ms and/or p90_ms)")
        for k in ("p50_ms", "p90_ms"):
            if k in b:
                setattr(out, k, _posnum(b[k], path, f"{f}.{k}"))
        if "published_ms" in b:
            _posnum(b["published_ms"], path, f"{f}.published_ms")
    elif kind == "relative":
        for k in ("reference", "max_ratio"):
            if k not in b:
                raise _err(path, f"{f}.{k}", "is missing")
        out.max_ratio = _posnum(b["max_ratio"], path, f"{f}.max_ratio")
        out.metric = b.get("metric", "p50")
        if out.metric not in RELATIVE_METRICS:
            raise _err(path, f"{f}.metric", f"must be one of {', '.join(RELATIVE_METRICS)}, got {out.metric!r}")
        ref = b["reference"]
        if ref != "gemm":
            rv = _variant(ref, path, f"{f}.reference")
            if rv not in variants:
                raise _err(path, f"{f}.reference", f"{ref} is not in the profile's variants list")
            if rv in bv:
                raise _err(path, f"{f}.reference", "must differ from the budget's variant")
        out.reference = ref
    elif kind == "coverage":
        if "min_int8_mac_share" not in b and "max_float_convs" not in b:
            raise _err(path, f"{f}.min_int8_mac_share", "is missing (a coverage budget needs min_int8_mac_share "
                                                        "and/or max_float_convs)")
        if "min_int8_mac_share" in b:
            out.min_int8_mac_share = _posnum(b["min_int8_mac_share"], path, f"{f}.min_int8_mac_share",
                                             allow_zero=True, hi=1.0)
        if "max_float_convs" in b:
            v = b["max_float_convs"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise _err(path, f"{f}.max_float_convs", f"must be a non-negative integer, got {v!r}")
            out.max_float_convs = v
        out.threads = []
    else:
        if "max_drop_pts" not in b:
            raise _err(path, f"{f}.max_drop_pts", "is missing")
        out.max_drop_pts = _posnum(b["max_drop_pts"], path, f"{f}.max_drop_pts", allow_zero=True)
        out.threads = []
    return out
