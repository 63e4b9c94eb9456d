"""Parity of an exported artifact against the eager PyTorch model.

Every artifact is run on the validation set at batch 1, 2 and 7 and compared with the eager
fp32 model's logits. Tolerances are stated per preset (``TOLERANCES``); an element passes when
``|artifact - eager| <= atol + rtol * scale``, where ``scale`` is the sample's largest eager
|logit| (a scale-aware ``numpy.allclose``). ``max_rel`` reports ``max |diff| / scale``.
Top-1 agreement must reach ``top1``; a flipped arg-max on a sample whose eager top-2 margin is
itself within the tolerance band is a tie (the two logits are indistinguishable at that
tolerance) and is counted in ``ties``, not as a disagreement.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .batching import run_batched
from .errors import storage_error

#: fp32 parity tolerances per preset (larger models accumulate more float reordering error).
TOLERANCES: dict[str, dict[str, float]] = {
    "tiny": {"atol": 1e-4, "rtol": 1e-4, "top1": 1.0},
    "edge": {"atol": 5e-4, "rtol": 5e-4, "top1": 1.0},
    "paper": {"atol": 1e-3, "rtol": 1e-3, "top1": 1.0},
}
DEFAULT_TOLERANCE = {"atol": 1e-3, "rtol": 1e-3, "top1": 1.0}

BATCHES = (1, 2, 7)
#: how many validation samples are run at batch 1 and 2 (all of them are run at batch 7)
SMALL_BATCH_SAMPLES = 14


def tolerance_for(preset: str) -> dict[str, float]:
    return dict(TOLERANCES.get(preset, DEFAULT_TOLERANCE))


def edge_cases(n_bands: int, size: tuple[int, int], seed: int = 0) -> tuple[np.ndarray, list[str]]:
    """Inputs that stress the in-graph ratios: dark (all-zero), saturated (1.0), one black band
    in turn (denominator 0), a near-black frame and a DN-quantised mid-grey."""
    h, w = size
    rng = np.random.default_rng(seed)
    xs, names = [np.zeros((n_bands, h, w), np.float32), np.ones((n_bands, h, w), np.float32)], ["all-zero", "saturated-1.0"]
    base = rng.uniform(0.05, 0.6, size=(n_bands, h, w)).astype(np.float32)
    for b in range(n_bands):
        x = base.copy()
        x[b] = 0.0
        xs.append(x)
        names.append(f"black-band-{b}")
    xs.append(np.full((n_bands, h, w), 1.0 / 65535.0, np.float32))
    names.append("one-DN")
    xs.append(np.round(base * 65535.0) / np.float32(65535.0))
    names.append("dn-quantised")
    return np.stack(xs).astype(np.float32), names


def compare(ref: np.ndarray, out: np.ndarray, tol: dict) -> dict:
    """Differences of ``out`` against ``ref`` ([N, C] logits) under ``tol``."""
    ref = np.asarray(ref, np.float64)
    out = np.asarray(out, np.float64)
    if ref.shape != out.shape:
        return {"ok": False, "error": f"output shape {list(out.shape)} != eager {list(ref.shape)}",
                "max_abs": None, "max_rel": None, "top1_agreement": 0.0, "ties": 0, "bad_samples": []}
    if not np.isfinite(out).all():
        bad = np.flatnonzero(~np.isfinite(out).all(1)).tolist()
        return {"ok": False, "error": "non-finite outputs", "max_abs": None, "max_rel": None,
                "top1_agreement": 0.0, "ties": 0, "bad_samples": bad}
    diff = np.abs(out - ref)
    scale = np.maximum(np.abs(ref).max(1, keepdims=True), 1e-12)
    budget = tol["atol"] + tol["rtol"] * scale
    within = (diff <= budget).all(1)
    rp, op = ref.argmax(1), out.argmax(1)
    srt = np.sort(ref, axis=1)
    margin = srt[:, -1] - srt[:, -2] if ref.shape[1] > 1 else np.full(len(ref), np.inf)
    flipped = rp != op
    tie = flipped & (margin <= 2 * budget[:, 0])
    agree = 1.0 - float((flipped & ~tie).mean()) if len(ref) else 1.0
    bad = np.flatnonzero(~within | (flipped & ~tie)).tolist()
    return {"ok": bool(within.all() and agree >= tol["top1"]),
            "max_abs": float(diff.max()) if diff.size else 0.0,
            "max_rel": float((diff / scale).max()) if diff.size else 0.0,
            "top1_agreement": agree, "ties": int(tie.sum()), "bad_samples": bad}


def validate_artifact(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, ref: np.ndarray,
                      tol: dict, names: list[str] | None = None, batches=BATCHES) -> dict:
    """Run ``fn`` on ``x`` at each batch size and compare with the eager logits ``ref``.

    Returns the manifest's ``parity`` dict plus ``ok``, ``per_batch`` and ``failures`` (rows
    of what disagreed), and ``logits`` (the largest-batch outputs, for accuracy)."""
    per_batch, failures, logits = {}, [], None
    for b in batches:
        n = len(x) if b == max(batches) else min(len(x), SMALL_BATCH_SAMPLES)
        try:
            out = run_batched(fn, x[:n], b)
        except Exception as e:  # noqa: BLE001 - any runtime error is a validation failure
            if storage_error(e) is not None:   # a full or failing disk stops the export
                raise
            per_batch[b] = {"ok": False, "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}
            failures.append({"batch": b, "sample": "-", "error": per_batch[b]["error"]})
            continue
        c = compare(ref[:n], out, tol)
        per_batch[b] = {k: v for k, v in c.items() if k != "bad_samples"}
        if b == max(batches):
            logits = out
        for i in c["bad_samples"][:10]:
            failures.append({"batch": b, "sample": names[i] if names and i < len(names) else str(i),
                             "max_abs": float(np.abs(out[i] - ref[i]).max()) if out.shape == ref[:n].shape else None,
                             "eager_top1": int(ref[i].argmax()),
                             "artifact_top1": int(out[i].argmax()) if out.ndim == 2 and i < len(out) else None})
        if not c["ok"] and not c["bad_samples"]:
            failures.append({"batch": b, "sample": "-", "error": c.get("error") or
                             f"top-1 agreement {c['top1_agreement']:.3f} < {tol['top1']}"})
    ok = all(p.get("ok") for p in per_batch.values())
    finite = [p for p in per_batch.values() if p.get("max_abs") is not None]
    return {
        "ok": ok,
        "max_abs": max((p["max_abs"] for p in finite), default=None),
        "max_rel": max((p["max_rel"] for p in finite), default=None),
        "top1_agreement": min((p.get("top1_agreement", 0.0) for p in per_batch.values()), default=0.0),
        "ties": max((p.get("ties", 0) for p in per_batch.values()), default=0),
        "batches": list(batches), "n_samples": int(len(x)), "tolerance": dict(tol),
        "per_batch": {str(k): v for k, v in per_batch.items()},
        "failures": failures, "logits": logits,
    }


def with_cases_subset(x: np.ndarray, ref: np.ndarray, names: list[str] | None, n_cases: int, y, pick):
    """The validation inputs (edge cases first, ``n_cases`` of them, then held-out samples)
    restricted to the edge cases and the held-out samples ``pick``: ``(x, ref, names, y)``, ``y``
    the held-out labels of ``pick`` (None stays None)."""
    pick = np.asarray(pick)
    sel = np.concatenate([np.arange(n_cases), n_cases + pick])
    return (np.ascontiguousarray(x[sel]), ref[sel], None if names is None else [names[i] for i in sel],
            None if y is None else y[pick])


def failure_table(rows: list[dict]) -> str:
    """One line per disagreement: arch, artifact, batch, sample, max |diff|, top-1."""
    lines = [f"{'arch':<14} {'artifact':<22} {'batch':>5}  {'sample':<16} {'max_abs':>10}  top1 eager/artifact"]
    for r in rows:
        if r.get("error"):
            lines.append(f"{r['arch']:<14} {r['artifact']:<22} {r['batch']!s:>5}  {r['sample']!s:<16} "
                         f"{'-':>10}  {r['error']}")
        else:
            ma = "-" if r.get("max_abs") is None else f"{r['max_abs']:.3g}"
            lines.append(f"{r['arch']:<14} {r['artifact']:<22} {r['batch']!s:>5}  {r['sample']!s:<16} "
                         f"{ma:>10}  {r.get('eager_top1')}/{r.get('artifact_top1')}")
    return "\n".join(lines)
