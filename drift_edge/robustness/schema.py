"""The robustness document read back: every field the report reads, checked at load, with bounds
far above what ``drift-edge robustness`` writes."""
from __future__ import annotations

from reprlib import repr as short

from ..records import is_finite_number, is_int

SCHEMA_VERSION = 1

#: the most a robustness document may hold (far more than ``drift-edge robustness`` writes: the
#: standard suite is 11 perturbations plus one per band, 17 or 21 for the built-in sensors; one
#: row per variant and perturbation, at most 32 artifacts per architecture); more is refused
MAX_PERTURBATIONS = 256
MAX_RESULTS = 50_000
MAX_RETENTION = 5_000
MAX_SAMPLES = 1 << 30
#: problems listed before the check stops (the report names the first)
MAX_ERRORS = 20


def _number_problem(r: dict, f: str, at: str, lo: float, hi: float | None, null: bool) -> list[str]:
    """``r[f]`` a finite number in [lo, hi] (``null``: or null/absent), else one line naming it."""
    v = r.get(f)
    if (v is None and null) or (is_finite_number(v) and v >= lo and (hi is None or v <= hi)):
        return []
    return [f"{at}.{f} must be a finite number in [{lo:g}, {'inf' if hi is None else f'{hi:g}'}]"
            f"{' or null' if null else ''}, got {short(v)}"]


def _strings(r: dict, keys, at: str, null: bool = False) -> list[str]:
    pre = f"{at}." if at else ""
    return [f"{pre}{f} must be a string{' or null' if null else ''}, got {short(r.get(f))}" for f in keys
            if not (isinstance(r.get(f), str) or (null and r.get(f) is None))]


def _result_problems(r, at: str) -> list[str]:
    """One ``results[]`` row: what the report's robustness table and its measured accuracy read."""
    if not isinstance(r, dict):
        return [f"{at} must be an object"]
    errs = _strings(r, ("arch", "runtime", "precision", "perturbation"), at)
    if "kind" in r:
        errs += _strings(r, ("kind",), at)
    errs += _number_problem(r, "accuracy", at, 0.0, 1.0, False)
    errs += _number_problem(r, "top1_agreement_fp32", at, 0.0, 1.0, True)
    n = r.get("n_samples")
    if not (is_int(n) and 1 <= n <= MAX_SAMPLES):
        errs.append(f"{at}.n_samples must be an integer in 1..{MAX_SAMPLES}, got {short(n)}")
    elif "paired_fp32" in r:
        errs += _paired_problems(r["paired_fp32"], n, f"{at}.paired_fp32")
    return errs


def _retention_problems(r, at: str) -> list[str]:
    """One ``retention[]`` row: what the report's retention table reads."""
    if not isinstance(r, dict):
        return [f"{at} must be an object"]
    errs = _strings(r, ("arch", "runtime", "precision"), at) + _strings(r, ("worst_perturbation",), at, null=True)
    for f in ("mean_accuracy_ratio", "min_accuracy_ratio"):
        errs += _number_problem(r, f, at, 0.0, None, True)
    for f in ("mean_top1_agreement_fp32", "min_top1_agreement_fp32"):
        errs += _number_problem(r, f, at, 0.0, 1.0, True)
    return errs


def _coverage_problems(results: list[dict], names: list[str]) -> list[str]:
    """One row per variant and perturbation, as :func:`evaluate_predictions` writes them, each
    perturbation one of ``names``, and one held-out set (one ``n_samples``) for all."""
    seen: dict[tuple, set] = {}
    known = set(names)
    for i, r in enumerate(results):
        key = (r["arch"], r["runtime"], r["precision"])
        if r["perturbation"] not in known:
            return [f"results[{i}].perturbation {short(r['perturbation'])} is not one of perturbations"]
        if r["perturbation"] in seen.setdefault(key, set()):
            return [f"results[{i}] repeats {short(key)} under {short(r['perturbation'])}"]
        seen[key].add(r["perturbation"])
        if r["n_samples"] != results[0]["n_samples"]:
            return [f"results[{i}].n_samples {r['n_samples']} is not results[0]'s {results[0]['n_samples']} "
                    "(one study is one held-out set)"]
    for key, got in seen.items():
        if len(got) != len(names):
            missing = next(p for p in names if p not in got)
            return [f"results hold no row of {short(key)} under {short(missing)} (one row per variant and "
                    "perturbation)"]
    return []


def validate_robustness(doc) -> list[str]:
    """Problems with a robustness results document (what ``report --robustness`` reads), each one
    line naming the field; empty when it has the shape :func:`run_robustness` writes: ``preset``
    and ``weights`` strings, ``perturbations`` distinct names, one ``results`` row per variant
    and perturbation (accuracy in [0, 1], ``n_samples`` the same positive integer in every row,
    ``paired_fp32`` four counts that add up to it), ``retention`` ratios >= 0 or null, and no list
    longer than ``MAX_*``."""
    if not isinstance(doc, dict):
        return ["must be a JSON object"]
    errs = []
    if doc.get("schema_version") != SCHEMA_VERSION or isinstance(doc.get("schema_version"), bool):
        errs.append(f"schema_version must be {SCHEMA_VERSION}, got {short(doc.get('schema_version'))}")
    errs += _strings(doc, ("preset", "weights"), "") + _strings(doc, ("data",), "", null=True)
    if doc.get("accuracy_meaningful") is not None and not isinstance(doc["accuracy_meaningful"], bool):
        errs.append(f"accuracy_meaningful must be true, false or null, got {short(doc['accuracy_meaningful'])}")
    names = doc.get("perturbations")
    if not (isinstance(names, list) and all(isinstance(p, str) for p in names)):
        errs.append("perturbations must be a list of names")
    elif len(names) > MAX_PERTURBATIONS:
        errs.append(f"perturbations has {len(names)} names, more than the {MAX_PERTURBATIONS} any run writes")
    elif len(set(names)) != len(names):
        errs.append("perturbations names one perturbation twice")
    for key, limit, check in (("results", MAX_RESULTS, _result_problems),
                              ("retention", MAX_RETENTION, _retention_problems)):
        rows = doc.get(key)
        if not isinstance(rows, list):
            errs.append(f"{key} must be a list")
            continue
        if len(rows) > limit:
            errs.append(f"{key} has {len(rows)} rows, more than the {limit} any drift-edge robustness writes")
            continue
        for i, r in enumerate(rows):
            errs += check(r, f"{key}[{i}]")
            if len(errs) > MAX_ERRORS:
                return errs
    return errs or _coverage_problems(doc["results"], names)


def _paired_problems(cells, n, at: str) -> list[str]:
    """A ``paired_fp32`` table: four non-negative integers that add up to ``n_samples``."""
    keys = ("both_right", "b", "c", "both_wrong")
    if not isinstance(cells, dict) or set(cells) != set(keys):
        return [f"{at} must be an object with {', '.join(keys)}, got {short(cells)}"]
    vals = [cells[k] for k in keys]
    if not all(is_int(x) and x >= 0 for x in vals):
        return [f"{at} must hold non-negative integers, got {short(cells)}"]
    if sum(vals) != n:
        return [f"{at} adds up to {sum(vals)}, not n_samples {n}"]
    return []
