"""Robustness of every deployed variant under controlled acquisition perturbations.

For each artifact listed in the export manifests (fp32 and int8, TorchScript and ONNX Runtime),
accuracy on the held-out split under each perturbation of :func:`drift_edge.perturb.standard_suite`,
with *the same perturbed inputs for every variant* (one seeded generator per perturbation), plus
"robustness retention" of each int8 variant against the fp32 artifact of the same runtime:
accuracy under a perturbation relative to fp32's accuracy under that same perturbation, and
top-1 agreement with fp32's predictions on the same perturbed inputs.

Everything here works from predictions (logits), never from stored summary numbers.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from reprlib import repr as short
from typing import Callable, Iterable

import numpy as np

from . import mdtable
from .deployed import Deployed, deployed_variants
from .errors import BadInput
from .metrics import accuracy
from .perturb import Perturbation, standard_suite
from .records import is_finite_number, is_int

SCHEMA_VERSION = 1
DEFAULT_JSON = Path("reports/latest-robustness.json")
# Artifacts with these statuses have a loadable file; "failed" ones usually have none.
EVALUATED_STATUSES = ("ok", "failed-tolerance", "failed-validation", "inconclusive")
PRECISION_ORDER = {"fp32": 0, "bf16": 1, "int8-dynamic": 2, "int8-static": 3}
RUNTIME_ORDER = {"torchscript": 0, "pt2": 1, "onnxruntime": 2, "openvino": 3}

Predictor = Callable[[np.ndarray], np.ndarray]


def _sort_key(v: Deployed):
    from .models import list_models
    order = list_models()
    return (order.index(v.arch) if v.arch in order else len(order), v.arch,
            RUNTIME_ORDER.get(v.runtime, 9), PRECISION_ORDER.get(v.precision, 9))


def find_variants(exports: str | Path, preset: str, archs: Iterable[str] | None = None, *,
                  allow_code: bool = False) -> tuple[list[Deployed], list[dict]]:
    """The variants of ``<exports>/<preset>/<arch>/manifest.json`` to evaluate
    (:func:`drift_edge.deployed.deployed_variants`: schema, containment, sha256; a record that
    leaves its folder or does not match its hash is refused, not skipped), in arch, runtime and
    precision order, and one ``{arch, runtime, precision, path, status, reason}`` row per listed
    artifact that cannot be run (no file, or a status with no predictions: skipped, failed to
    build). TorchScript and .pt2 not made here are refused unless ``allow_code`` (drift_edge.trust).
    """
    variants, skipped = deployed_variants(exports, preset, archs, statuses=EVALUATED_STATUSES, allow_code=allow_code)
    return sorted(variants, key=_sort_key), skipped


def load_predictor(variant: Deployed, threads: int | None = None, allow_code: bool = False) -> Predictor:
    """A numpy ``[N, B, H, W] -> logits [N, C]`` callable for the artifact, loaded by the
    deploy-side loader (:func:`drift_edge.runtime.load` on the manifest: contained and
    sha256-verified)."""
    from . import runtime
    clf = runtime.load(variant.manifest_path, runtime=variant.runtime, precision=variant.precision,
                       threads=threads, allow_failed=True, allow_code=allow_code)
    return clf.logits


def perturbation_seed(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index)])


def perturb_all(x: np.ndarray, suite: list[Perturbation], seed: int) -> list[np.ndarray]:
    """Perturbed copies of ``x``, one per perturbation, each from its own seeded generator, so
    the same call gives bit-identical inputs for every variant."""
    out = []
    for i, p in enumerate(suite):
        xp = np.ascontiguousarray(p.apply(x.copy(), perturbation_seed(seed, i)), dtype=np.float32)
        if xp.shape != x.shape:
            raise BadInput(f"perturbation {p.name!r} changed the input shape {x.shape} -> {xp.shape}")
        out.append(xp)
    return out


def _batched(fn: Predictor, x: np.ndarray, batch: int) -> np.ndarray:
    return np.concatenate([np.asarray(fn(x[i:i + batch])) for i in range(0, len(x), batch)], 0)


def evaluate_predictions(preds: dict[tuple[str, str, str], list[np.ndarray]], y: np.ndarray,
                         suite: list[Perturbation]) -> list[dict]:
    """Result rows from predicted labels ``preds[(arch, runtime, precision)][perturbation index]``.

    ``top1_agreement_fp32`` compares with the fp32 variant of the same arch and runtime on the
    same perturbed inputs (1.0 for fp32 itself; None where that runtime has no fp32 artifact), and
    ``paired_fp32`` is the paired table against it (drift_edge.retention: ``both_right``, ``b``
    fp32 right and this variant wrong, ``c`` the reverse, ``both_wrong``), what the report judges
    a reduced precision's accuracy drop on: measured on the deploy session's own predictions in
    this run, never taken from a manifest.
    """
    y = np.asarray(y)
    rows = []
    for key, per in preds.items():
        arch, rt, prec = key
        ref = preds.get((arch, rt, "fp32"))
        for i, p in enumerate(suite):
            agree = None if ref is None else float((per[i] == ref[i]).mean())
            row = {"arch": arch, "runtime": rt, "precision": prec, "perturbation": p.name,
                   "kind": p.kind, "value": p.value, "accuracy": accuracy(y, per[i]),
                   "top1_agreement_fp32": agree, "n_samples": int(len(y))}
            if ref is not None:
                mine, theirs = per[i] == y, ref[i] == y
                row["paired_fp32"] = {"both_right": int((mine & theirs).sum()), "b": int((theirs & ~mine).sum()),
                                      "c": int((mine & ~theirs).sum()), "both_wrong": int((~mine & ~theirs).sum())}
            rows.append(row)
    return rows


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


def retention_summary(results: list[dict]) -> list[dict]:
    """Per int8 variant: accuracy under each perturbation / fp32's (same arch, runtime) under the
    same perturbation; mean, min and the perturbation where the ratio is lowest.

    A perturbation where fp32 is at 0 % accuracy has no ratio and is left out of mean/min."""
    by = {}
    for r in results:
        by.setdefault((r["arch"], r["runtime"], r["precision"]), {})[r["perturbation"]] = r
    out = []
    for (arch, rt, prec), rows in by.items():
        if prec == "fp32":   # every reduced precision (bf16, int8) is held to fp32 of its runtime
            continue
        ref = by.get((arch, rt, "fp32"))
        rec = {"arch": arch, "runtime": rt, "precision": prec, "mean_accuracy_ratio": None,
               "min_accuracy_ratio": None, "worst_perturbation": None, "mean_top1_agreement_fp32": None,
               "min_top1_agreement_fp32": None, "n_perturbations": 0}
        if ref is None:
            rec["note"] = f"no fp32 {rt} artifact to compare with"
            out.append(rec)
            continue
        ratios = {name: r["accuracy"] / ref[name]["accuracy"]
                  for name, r in rows.items() if name in ref and ref[name]["accuracy"] > 0}
        agree = [r["top1_agreement_fp32"] for r in rows.values() if r["top1_agreement_fp32"] is not None]
        if ratios:
            worst = min(ratios, key=ratios.get)
            rec.update(mean_accuracy_ratio=float(np.mean(list(ratios.values()))),
                       min_accuracy_ratio=float(ratios[worst]), worst_perturbation=worst,
                       n_perturbations=len(ratios))
        if agree:
            rec.update(mean_top1_agreement_fp32=float(np.mean(agree)),
                       min_top1_agreement_fp32=float(np.min(agree)))
        out.append(rec)
    return out


def _weights_label(variants: list[Deployed]) -> str:
    ws = sorted({v.weights for v in variants})
    return ws[0] if len(ws) == 1 else "mixed"


def _predict_all(variants, xs, batch, loader, jobs, progress, what, allow_code: bool = False
                 ) -> dict[tuple, list[np.ndarray]]:
    from concurrent.futures import ThreadPoolExecutor

    from .hostinfo import core_counts
    cores = core_counts()["cores_usable"]
    jobs = max(1, min(len(variants), jobs if jobs is not None else cores))
    threads = max(1, cores // jobs) if jobs > 1 else None

    def one(item):
        n, v = item
        if progress:
            print(f"[{n}/{len(variants)}] {v.name} ({v.status}): {what}", file=sys.stderr, flush=True)
        fn = load_predictor(v, threads, allow_code) if loader is load_predictor else loader(v)
        return v.key, [_batched(fn, xp, batch).argmax(1) for xp in xs]

    if jobs == 1:
        return dict(map(one, enumerate(variants, 1)))
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return dict(pool.map(one, enumerate(variants, 1)))


def run_robustness(preset: str = "tiny", exports: str | Path = "exports", archs=None, *,
                   data: str = "synthetic", n_samples: int | None = None, seed: int = 42,
                   batch: int = 32, progress: bool = True,
                   loader: Callable[[Deployed], Predictor] = load_predictor, jobs: int | None = None,
                   allow_code: bool = False) -> dict:
    """Evaluate every runnable artifact of the preset's exports under the standard suite and
    return the report dict (schema in docs/reports-and-studies.md, "`drift-edge robustness`").

    ``jobs`` variants are evaluated at a time (default: one per usable core), each session with
    the usable cores shared among them: the runtimes release the GIL while they compute, so two
    one-thread sessions keep two cores busy where one two-thread session of a small model does
    not. Nothing here is timed; the predictions do not depend on it."""
    from .data import load_split
    from .models.config import ModelConfig

    variants, skipped = find_variants(exports, preset, archs, allow_code=allow_code)
    if not variants:
        raise BadInput(f"no runnable artifacts in {Path(exports) / preset}/ "
                       f"({len(skipped)} listed, none with a loadable file)")
    cfgs = [ModelConfig.from_dict(v.manifest["config"]) for v in variants]
    specs = {(c.sensor, tuple(c.input_size), tuple(c.class_names)) for c in cfgs}
    if len(specs) > 1:
        raise BadInput(f"exports of preset {preset} disagree on sensor/input size/classes ({sorted(specs)}); "
                       "run robustness on one kind at a time with --arch")
    # the held-out side of the very dataset the models were trained and exported on (the spec the
    # export recorded); n_samples takes an evenly spread subset of it (never a different dataset)
    specs = {json.dumps((v.manifest.get("eval") or {}).get("data_spec"), sort_keys=True) for v in variants}
    if data == "synthetic" and len(specs) > 1:
        raise BadInput(f"exports of preset {preset} were evaluated on different synthetic datasets; run robustness "
                       "on one architecture at a time with --arch")
    spec = (variants[0].manifest.get("eval") or {}).get("data_spec") if data == "synthetic" else None
    x, y, _info = load_split(data, cfgs[0], "test", seed=42, spec=spec)
    if n_samples is not None and n_samples < len(y):
        pick = np.unique(np.linspace(0, len(y) - 1, n_samples).round().astype(int))
        x, y = x[pick], y[pick]
    suite = standard_suite(list(cfgs[0].band_names))
    xs = perturb_all(x, suite, seed)   # computed once: identical inputs for every variant
    preds = _predict_all(variants, xs, batch, loader, jobs, progress, f"{len(suite)} perturbations x {len(y)} samples",
                         allow_code)
    results = evaluate_predictions(preds, y, suite)
    wl = _weights_label(variants)
    return {
        "schema_version": SCHEMA_VERSION,
        "preset": preset,
        "data": data,
        "weights": wl,
        "weights_by_arch": {v.arch: v.weights for v in variants},
        "accuracy_meaningful": wl == "trained",
        "seed": seed,
        "exports": str(exports),
        "perturbations": [p.name for p in suite],
        "perturbation_inputs": [{"name": p.name, "kind": p.kind, "value": p.value,
                                 "sha256": hashlib.sha256(xp.tobytes()).hexdigest()}
                                for p, xp in zip(suite, xs)],
        "variants": [{"arch": v.arch, "runtime": v.runtime, "precision": v.precision,
                      "path": str(v.path), "status": v.status, "weights": v.weights} for v in variants],
        "skipped": skipped,
        "results": results,
        "retention": retention_summary(results),
    }


def random_init_warning(report: dict) -> str | None:
    if report.get("weights") == "trained":
        return None
    ri = sorted(a for a, w in report.get("weights_by_arch", {}).items() if w != "trained")
    return ("WARNING: RANDOM-INIT WEIGHTS (" + ", ".join(ri) + "): these exports were never trained, "
            "so the accuracies below are NOT meaningful; only int8-vs-fp32 agreement is. "
            "Export from trained checkpoints for real robustness figures.")


def _fmt(v, pct=True):
    if v is None:
        return "-"
    return f"{100 * v:.1f}" if pct else f"{v:.3f}"


def markdown(report: dict) -> str:
    """Per architecture: rows perturbation, columns variant (runtime precision), accuracy %;
    then the retention table of the int8 variants."""
    lines = [f"## Robustness under acquisition perturbations ({report['preset']}, data {report['data']}, "
             f"weights {report['weights']})", ""]
    warn = random_init_warning(report)
    if warn:
        lines += [f"**{warn}**", ""]
    n = report["results"][0]["n_samples"] if report["results"] else 0
    lines += [f"Accuracy (%) on {n} held-out samples; the same perturbed inputs for every variant "
              f"(seed {report['seed']}).", ""]
    by_arch: dict[str, dict] = {}
    for r in report["results"]:
        by_arch.setdefault(r["arch"], {})[(r["runtime"], r["precision"], r["perturbation"])] = r
    for arch, cells in by_arch.items():
        cols = sorted({(rt, pr) for rt, pr, _ in cells},
                      key=lambda c: (RUNTIME_ORDER.get(c[0], 9), PRECISION_ORDER.get(c[1], 9)))
        lines.append(f"### {arch}")
        lines.append("")
        rows = [[name, *(_fmt(cells[(rt, pr, name)]["accuracy"]) if (rt, pr, name) in cells else None
                         for rt, pr in cols)] for name in report["perturbations"]]
        lines += [mdtable.markdown(["perturbation", *(f"{rt} {pr}" for rt, pr in cols)], rows,
                                   align="l" + "r" * len(cols)), ""]
    if report["retention"]:
        lines += ["### Robustness retention of int8 against fp32 (same runtime)", "",
                  "accuracy ratio = int8 accuracy / fp32 accuracy under the same perturbation; "
                  "agreement = top-1 agreement with fp32 on the same perturbed inputs", ""]
        rows = [[r["arch"], r["runtime"], r["precision"], _fmt(r["mean_accuracy_ratio"], False),
                 _fmt(r["min_accuracy_ratio"], False), r["worst_perturbation"],
                 _fmt(r["mean_top1_agreement_fp32"], False), _fmt(r["min_top1_agreement_fp32"], False)]
                for r in report["retention"]]
        lines += [mdtable.markdown(["arch", "runtime", "precision", "mean acc. ratio", "min acc. ratio",
                                    "worst perturbation", "mean agreement", "min agreement"], rows,
                                   align="lllrrlrr"), ""]
    if report.get("skipped"):
        lines += ["Not evaluated: " + "; ".join(f"{s['arch']} {s['runtime']} {s['precision']} ({s['reason']})"
                                                for s in report["skipped"]), ""]
    return "\n".join(lines)


def plot_png(report: dict) -> bytes:
    """Accuracy per perturbation, one panel per architecture, one line per variant (PNG bytes)."""
    from .figures import new_figure, png_bytes

    names = report["perturbations"]
    archs = list(dict.fromkeys(r["arch"] for r in report["results"]))
    fig = new_figure(figsize=(max(9, 0.45 * len(names) + 5), 3.0 * len(archs) + 1.8), layout=None)
    axes = fig.subplots(len(archs), 1, squeeze=False, sharex=True)
    styles = {"fp32": "-", "bf16": "-.", "int8-dynamic": "--", "int8-static": ":"}
    for ax, arch in zip(axes[:, 0], archs):
        series: dict[tuple, dict] = {}
        for r in report["results"]:
            if r["arch"] == arch:
                series.setdefault((r["runtime"], r["precision"]), {})[r["perturbation"]] = r["accuracy"]
        for (rt, pr), acc in sorted(series.items(), key=lambda kv: (RUNTIME_ORDER.get(kv[0][0], 9),
                                                                    PRECISION_ORDER.get(kv[0][1], 9))):
            ax.plot(range(len(names)), [100 * acc.get(n, np.nan) for n in names],
                    styles.get(pr, "-"), marker="os"[RUNTIME_ORDER.get(rt, 0) % 2], ms=4,
                    label=f"{rt} {pr}")
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(arch, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1, 0].set_xticks(range(len(names)))
    axes[-1, 0].set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    title = f"Robustness, preset {report['preset']}, data {report['data']}"
    if report["weights"] != "trained":
        title += f"\nRANDOM-INIT WEIGHTS ({report['weights']}): accuracy NOT meaningful"
    fig.suptitle(title, fontsize=11, color="black" if report["weights"] == "trained" else "red")
    fig.tight_layout()
    return png_bytes(fig, dpi=90)
