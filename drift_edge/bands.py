"""Sensor descriptions, band-ratio pairs and the in-graph ratio computation.

Band order and names live here (data), never in model code. Ratios follow the paper's
Eq. (2): ``R_k = X_p / (X_q + eps)`` over ordered pairs ``(p, q)``, ``p != q``.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations
from typing import Sequence

import torch

from .errors import BadInput


@dataclass(frozen=True)
class Sensor:
    name: str
    band_names: tuple[str, ...]
    wavelengths_nm: tuple[float, ...]
    description: str = ""

    @property
    def n_bands(self) -> int:
        return len(self.band_names)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "band_names": list(self.band_names),
            "wavelengths_nm": list(self.wavelengths_nm),
            "n_bands": self.n_bands,
            "description": self.description,
        }


# MicaSense RedEdge-P: blue, green, red, red edge, NIR, panchromatic (paper, Fig. 1).
REDEDGE_P = Sensor(
    name="rededge-p",
    band_names=("blue", "green", "red", "red_edge", "nir", "panchromatic"),
    wavelengths_nm=(475.0, 560.0, 668.0, 717.0, 842.0, 634.5),
    description="MicaSense RedEdge-P six-band multispectral camera (oil-on-soil)",
)

# The paper's 10-band NIR camera (713-920 nm, water-on-grass); evenly spaced centres.
NIR10 = Sensor(
    name="nir-10",
    band_names=tuple(f"nir_{int(round(w))}" for w in
                     [713 + i * (920 - 713) / 9 for i in range(10)]),
    wavelengths_nm=tuple(round(713 + i * (920 - 713) / 9, 1) for i in range(10)),
    description="10-band NIR camera, 713-920 nm (water-on-grass)",
)

SENSORS: dict[str, Sensor] = {s.name: s for s in (REDEDGE_P, NIR10)}


def get_sensor(name: str) -> Sensor:
    try:
        return SENSORS[name]
    except KeyError:
        raise BadInput(
            f"unknown sensor {name!r}; valid sensors: {', '.join(sorted(SENSORS))}"
        ) from None


def all_ordered_pairs(n_bands: int) -> list[tuple[int, int]]:
    """All ordered pairs (p, q), p != q, in lexicographic order: B(B-1) of them."""
    if n_bands < 2:
        raise BadInput(f"band ratios need at least 2 bands, got {n_bands}")
    return list(permutations(range(n_bands), 2))


def validate_pairs(pairs: Sequence[Sequence[int]], n_bands: int) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    if len(pairs) == 0:
        raise BadInput("ratio pairs must not be empty")
    for pair in pairs:
        if len(pair) != 2:
            raise BadInput(f"ratio pair {pair!r} must have exactly two band indices")
        p, q = int(pair[0]), int(pair[1])
        if not (0 <= p < n_bands and 0 <= q < n_bands):
            raise BadInput(f"ratio pair ({p}, {q}) out of range for {n_bands} bands")
        if p == q:
            raise BadInput(f"ratio pair ({p}, {q}) divides a band by itself")
        out.append((p, q))
    if len(set(out)) != len(out):
        raise BadInput("ratio pairs contain duplicates")
    return out


def parse_pairs(text: str, n_bands: int) -> list[tuple[int, int]]:
    """Parse ``"4/2,4/0"`` (0-based numerator/denominator) or ``"all"``."""
    if text.strip() == "all":
        return all_ordered_pairs(n_bands)
    pairs = []
    for item in text.split(","):
        bits = item.strip().split("/")
        if len(bits) != 2 or not all(b.strip().isdigit() for b in bits):
            raise BadInput(f"bad ratio pair {item!r}; write pairs as p/q, e.g. 4/2,4/0")
        pairs.append((int(bits[0]), int(bits[1])))
    return validate_pairs(pairs, n_bands)


def pair_names(pairs: Sequence[tuple[int, int]], sensor: Sensor | None = None) -> list[str]:
    """Paper style names, B1/B2 (1-based) or band names when a sensor is given."""
    if sensor is None:
        return [f"B{p + 1}/B{q + 1}" for p, q in pairs]
    return [f"{sensor.band_names[p]}/{sensor.band_names[q]}" for p, q in pairs]


class BandRatios(torch.nn.Module):
    """Computes the ratio tensor inside the model, with index_select and division only.

    ``clamp`` bounds the ratio from above: where a denominator is (near) zero the ratio
    would reach ``X_p / eps``; clamping keeps such dark pixels from dominating the stream.
    Inputs are expected to be non-negative reflectance-like values; negative values
    (noise after dark-frame subtraction) are clipped to zero first.
    """

    def __init__(self, pairs: Sequence[tuple[int, int]], eps: float = 1e-3,
                 clamp: float | None = 50.0):
        super().__init__()
        if eps <= 0:
            raise BadInput(f"eps must be > 0, got {eps}")
        if clamp is not None and clamp <= 0:
            raise BadInput(f"clamp must be > 0 or None, got {clamp}")
        self.pairs = [tuple(p) for p in pairs]
        self.eps = float(eps)
        self.clamp = None if clamp is None else float(clamp)
        self.register_buffer("num_idx", torch.tensor([p for p, _ in pairs], dtype=torch.long),
                             persistent=False)
        self.register_buffer("den_idx", torch.tensor([q for _, q in pairs], dtype=torch.long),
                             persistent=False)

    @property
    def n_ratios(self) -> int:
        return len(self.pairs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.clamp(x, min=0.0)
        num = torch.index_select(x, 1, self.num_idx)
        den = torch.index_select(x, 1, self.den_idx)
        r = num / (den + self.eps)
        if self.clamp is not None:
            r = torch.clamp(r, max=self.clamp)
        return r
