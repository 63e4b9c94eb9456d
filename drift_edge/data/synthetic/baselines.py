"""Single-ratio rule baselines: a threshold on one band ratio's centre-minus-border statistic."""
from __future__ import annotations

import numpy as np


def ratio_statistics(x: np.ndarray, eps: float = 1e-4, centre: float = 0.5, chunk: int = 64) -> dict:
    """Per sample and ordered band pair ``(p, q)``: the image mean of ``log((X_p + eps) /
    (X_q + eps))`` and its centre-minus-border contrast (mean over the central square of side
    ``centre * size`` minus the mean over the rest). Returns ``{"pairs", "mean", "contrast"}``,
    the statistics [N, K]."""
    n, b, h, w = x.shape
    pairs = [(p, q) for p in range(b) for q in range(b) if p != q]
    ch, cw = max(int(round(h * centre / 2)), 1), max(int(round(w * centre / 2)), 1)
    inner = np.zeros((h, w), bool)
    inner[h // 2 - ch:h // 2 + ch, w // 2 - cw:w // 2 + cw] = True
    pi, qi = np.array([p for p, _ in pairs]), np.array([q for _, q in pairs])
    mean = np.empty((n, len(pairs)), np.float64)
    contrast = np.empty_like(mean)
    for i in range(0, n, chunk):
        lx = np.log(x[i:i + chunk] + np.float32(eps))
        lr = lx[:, pi] - lx[:, qi]                                          # [n, K, H, W]
        mean[i:i + chunk] = lr.mean((2, 3), dtype=np.float64)
        contrast[i:i + chunk] = lr[:, :, inner].mean(2, dtype=np.float64) - lr[:, :, ~inner].mean(2, dtype=np.float64)
    return {"pairs": pairs, "mean": mean, "contrast": contrast}


def best_threshold(s: np.ndarray, y: np.ndarray) -> tuple[float, int, float]:
    """The threshold rule ``predict 1 iff sign * (s - t) > 0`` of best accuracy on ``(s, y)``
    (binary ``y``): ``(t, sign, accuracy)``; ``t`` at a midpoint between distinct values."""
    s, y = np.asarray(s, np.float64), np.asarray(y, np.int64)
    o = np.argsort(s, kind="stable")
    s, y = s[o], y[o]
    n, n1 = len(y), int(y.sum())
    ones_le = np.concatenate([[0], np.cumsum(y)])           # class-1 count among the k smallest
    k = np.arange(n + 1)
    acc_up = ((k - ones_le) + (n1 - ones_le)) / n           # predict 1 above the cut
    acc = np.stack([acc_up, 1.0 - acc_up])
    valid = np.ones(n + 1, bool)
    valid[1:n] = s[1:] > s[:-1]                             # cut only between distinct values
    acc[:, ~valid] = -1.0
    sign_i, cut = np.unravel_index(int(np.argmax(acc)), acc.shape)
    lo = s[cut - 1] if cut > 0 else s[0] - 1.0
    hi = s[cut] if cut < n else s[-1] + 1.0
    return float((lo + hi) / 2), (1 if sign_i == 0 else -1), float(acc[sign_i, cut])


def rule_accuracy(s, y, t, sign) -> float:
    s, y = np.asarray(s, np.float64), np.asarray(y)
    return float(((sign * (s - t) > 0).astype(np.int64) == y).mean())


def ratio_rule_baseline(x_train, y_train, x_test, y_test, eps: float = 1e-4, centre: float = 0.5) -> list[dict]:
    """Every single-ratio threshold rule: for each ordered pair and statistic (``mean``,
    ``contrast``, :func:`ratio_statistics`), the threshold chosen on the train side and its
    test accuracy, and the oracle (best threshold on the test side itself). Best first."""
    st_tr, st_te = ratio_statistics(x_train, eps, centre), ratio_statistics(x_test, eps, centre)
    rows = []
    for stat in ("mean", "contrast"):
        for k, (p, q) in enumerate(st_tr["pairs"]):
            t, sign, acc_tr = best_threshold(st_tr[stat][:, k], y_train)
            rows.append({"pair": (p, q), "statistic": stat, "threshold": t, "sign": sign, "train_accuracy": acc_tr,
                         "test_accuracy": rule_accuracy(st_te[stat][:, k], y_test, t, sign),
                         "oracle_test_accuracy": best_threshold(st_te[stat][:, k], y_test)[2]})
    return sorted(rows, key=lambda r: -r["test_accuracy"])
