"""Controlled perturbations of raw-band inputs ``[N, B, H, W]`` for robustness studies.

Each perturbation is a pure function of the input and a numpy Generator, named so a table
row says exactly what was done. Values stay non-negative (reflectance-like inputs).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Perturbation:
    name: str          # e.g. "gain x0.25"
    kind: str          # gain | band-jitter | noise | band-drop | shadow | none
    value: float | int | str
    apply: Callable[[np.ndarray, np.random.Generator], np.ndarray]


def global_gain(x: np.ndarray, factor: float) -> np.ndarray:
    """Illumination change: every band scaled by the same factor (paper Eq. 1, g shared)."""
    return (x * np.float32(factor)).astype(np.float32)


def band_gain_jitter(x: np.ndarray, rng: np.random.Generator, spread: float) -> np.ndarray:
    """Per-sample, per-band gain drawn log-uniformly in [1/(1+spread), 1+spread]."""
    lo, hi = -np.log1p(spread), np.log1p(spread)
    g = np.exp(rng.uniform(lo, hi, size=(x.shape[0], x.shape[1], 1, 1))).astype(np.float32)
    return x * g


def additive_noise(x: np.ndarray, rng: np.random.Generator, snr_db: float) -> np.ndarray:
    """Gaussian noise at a stated SNR (dB) relative to each sample's mean signal power."""
    power = np.mean(x.astype(np.float64) ** 2, axis=(1, 2, 3), keepdims=True)
    sigma = np.sqrt(power / (10.0 ** (snr_db / 10.0)))
    noisy = x + rng.standard_normal(x.shape) * sigma
    return np.clip(noisy, 0.0, None).astype(np.float32)


def band_drop(x: np.ndarray, band: int) -> np.ndarray:
    """One band missing (a failed sensor channel): zeroed."""
    out = x.copy()
    out[:, band] = 0.0
    return out


def shadow(x: np.ndarray, rng: np.random.Generator, strength: float) -> np.ndarray:
    """A smooth shadow: a random half-plane edge blurred over ~1/8 of the image, darkening
    all bands by up to ``strength`` (0..1) on the shaded side."""
    n, _, h, w = x.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    theta = rng.uniform(0, 2 * np.pi, size=n)
    offset = rng.uniform(-0.25, 0.25, size=n) * max(h, w)
    cy, cx = h / 2, w / 2
    d = (np.cos(theta)[:, None, None] * (xx - cx) + np.sin(theta)[:, None, None] * (yy - cy)
         - offset[:, None, None])
    soft = 1.0 / (1.0 + np.exp(-d / max(1.0, max(h, w) / 16)))
    mask = 1.0 - strength * soft
    return (x * mask[:, None].astype(np.float32)).astype(np.float32)


def standard_suite(band_names: list[str]) -> list[Perturbation]:
    """The suite of ``drift-edge robustness`` (docs/reports-and-studies.md, "Experiments"): gain x0.25..x2, band
    jitter, noise at SNRs, each band missing in turn, shadows."""
    suite = [Perturbation("clean", "none", 0, lambda x, r: x)]
    for f in (0.25, 0.5, 1.5, 2.0):
        suite.append(Perturbation(f"gain x{f:g}", "gain", f, lambda x, r, f=f: global_gain(x, f)))
    for s in (0.1, 0.3):
        suite.append(Perturbation(f"band jitter +-{int(s * 100)}%", "band-jitter", s,
                                  lambda x, r, s=s: band_gain_jitter(x, r, s)))
    for snr in (30, 20, 10):
        suite.append(Perturbation(f"noise {snr} dB SNR", "noise", snr,
                                  lambda x, r, snr=snr: additive_noise(x, r, snr)))
    for b, name in enumerate(band_names):
        suite.append(Perturbation(f"{name} missing", "band-drop", b, lambda x, r, b=b: band_drop(x, b)))
    for st in (0.5, 0.8):
        suite.append(Perturbation(f"shadow {int(st * 100)}%", "shadow", st,
                                  lambda x, r, st=st: shadow(x, r, st)))
    return suite
