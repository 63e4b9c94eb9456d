"""Training-time augmentation of multispectral batches (torch, per batch, seeded).

Each sample of a batch ``x [N, B, H, W]`` independently gets, in this order:

- a rotation by ``k * 90`` degrees, ``k`` uniform in {0, 1, 2, 3} (in {0, 2} for non-square
  images, which a quarter turn would reshape), counter-clockwise as ``torch.rot90``;
- a horizontal flip (left-right, the width axis) with probability 1/2;
- a vertical flip (top-bottom, the height axis) with probability 1/2;
- a per-band gain ``x[:, b] * s_b`` with ``log s_b`` uniform in ``[-log(1 + j), log(1 + j)]``
  (``j = gain_jitter``), i.e. ``s_b`` in ``[1 / (1 + j), 1 + j]``: the paper's ``g_b`` of Eq. 1
  (light colour, sensor gain), which ratios only partly cancel.

Geometry never mixes bands (band order is kept); the ground has no preferred orientation
seen from a UAV, so all eight symmetries of the square are label-preserving. The random
draws are the same whichever operations are enabled (one generator stream per batch), so a
recipe is reproducible from its seed, and a disabled recipe returns the batch unchanged.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch

from ..errors import BadInput


@dataclass(frozen=True)
class Augment:
    hflip: bool = True
    vflip: bool = True
    rot90: bool = True
    gain_jitter: float = 0.1

    def __post_init__(self):
        if not 0.0 <= self.gain_jitter < 10.0:
            raise BadInput(f"gain_jitter must be in [0, 10), got {self.gain_jitter}")

    @property
    def enabled(self) -> bool:
        return bool(self.hflip or self.vflip or self.rot90 or self.gain_jitter > 0)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "Augment":
        if d is None:
            return NO_AUGMENT
        known = {f.name for f in fields(cls)}
        if set(d) - known:
            raise BadInput(f"unknown augmentation settings {sorted(set(d) - known)}; known: {sorted(known)}")
        return cls(**d)


NO_AUGMENT = Augment(hflip=False, vflip=False, rot90=False, gain_jitter=0.0)
DEFAULT_AUGMENT = Augment()


def generator(seed: int) -> torch.Generator:
    """The augmentation stream of a training run (independent of the model's init stream)."""
    return torch.Generator().manual_seed((int(seed) * 1_000_003 + 0xA06) % (2 ** 63))


def draw(n: int, n_bands: int, square: bool, gen: torch.Generator, gain_jitter: float) -> dict:
    """The random parameters of one batch: ``k`` [N] quarter turns, ``hflip``/``vflip`` [N] bool,
    ``gain`` [N, B]. Always the same number of draws from ``gen``."""
    k = torch.randint(0, 4, (n,), generator=gen)
    if not square:
        k = (k // 2) * 2
    flips = torch.rand((2, n), generator=gen) < 0.5
    u = torch.rand((n, n_bands), generator=gen, dtype=torch.float64)
    half = math.log1p(gain_jitter)
    gain = torch.exp((2.0 * u - 1.0) * half)
    return {"k": k, "hflip": flips[0], "vflip": flips[1], "gain": gain}


def augment_batch(x: torch.Tensor, gen: torch.Generator, aug: Augment = DEFAULT_AUGMENT, *,
                  return_params: bool = False):
    """``x [N, B, H, W]`` augmented per sample (module docstring); a new tensor unless the
    recipe is disabled, in which case ``x`` itself. With ``return_params`` also the applied
    parameters (disabled operations show as identity: ``k = 0``, no flip, gain 1)."""
    if x.ndim != 4:
        raise BadInput(f"augment_batch needs [N, B, H, W], got shape {tuple(x.shape)}")
    n, b, h, w = x.shape
    p = draw(n, b, h == w, gen, aug.gain_jitter)
    if not aug.rot90:
        p["k"] = torch.zeros_like(p["k"])
    if not aug.hflip:
        p["hflip"] = torch.zeros_like(p["hflip"])
    if not aug.vflip:
        p["vflip"] = torch.zeros_like(p["vflip"])
    if aug.gain_jitter <= 0:
        p["gain"] = torch.ones_like(p["gain"])
    out = x
    if aug.enabled:
        out = x.clone()
        for kk in (1, 2, 3):
            sel = p["k"] == kk
            if bool(sel.any()):
                out[sel] = torch.rot90(x[sel], kk, dims=(2, 3))
        out = torch.where(p["hflip"][:, None, None, None], out.flip(3), out)
        out = torch.where(p["vflip"][:, None, None, None], out.flip(2), out)
        if aug.gain_jitter > 0:
            out = out * p["gain"].to(out.dtype)[:, :, None, None]
    return (out, p) if return_params else out
