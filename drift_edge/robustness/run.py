"""Running the study: the deployed variants, the same seeded perturbed inputs for every variant,
accuracy per perturbation and retention of each int8 variant against its runtime's fp32."""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .. import catalog
from ..deployed import Deployed, deployed_variants
from ..errors import BadInput
from ..metrics import accuracy
from ..perturb import Perturbation, standard_suite
from .schema import SCHEMA_VERSION

DEFAULT_JSON = Path("reports/latest-robustness.json")
# Artifacts with these statuses have a loadable file; "failed" ones usually have none.
EVALUATED_STATUSES = ("ok", "failed-tolerance", "failed-validation", "inconclusive")
PRECISION_ORDER = {"fp32": 0, "bf16": 1, "int8-dynamic": 2, "int8-static": 3}

Predictor = Callable[[np.ndarray], np.ndarray]


def _sort_key(v: Deployed):
    from ..models import list_models
    order = list_models()
    return (order.index(v.arch) if v.arch in order else len(order), v.arch,
            catalog.order_key(v.runtime), PRECISION_ORDER.get(v.precision, 9))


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
    from .. import runtime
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

    from ..hostinfo import core_counts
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
    from ..data import load_split
    from ..models.config import ModelConfig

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
