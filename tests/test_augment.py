import math

import pytest
import torch

from drift_edge.data.augment import (DEFAULT_AUGMENT, NO_AUGMENT, Augment, augment_batch, draw, generator)
from drift_edge.errors import BadInput


def _batch(n=64, b=5, h=6, w=6):
    return torch.arange(n * b * h * w, dtype=torch.float32).reshape(n, b, h, w) + 1.0


def test_disabled_recipe_is_identity_and_consumes_the_same_draws():
    x = _batch()
    g1, g2 = generator(3), generator(3)
    out, p = augment_batch(x, g1, NO_AUGMENT, return_params=True)
    assert out is x and not NO_AUGMENT.enabled
    assert (p["k"] == 0).all() and not p["hflip"].any() and not p["vflip"].any() and (p["gain"] == 1).all()
    draw(len(x), x.shape[1], True, g2, 0.0)
    assert torch.equal(torch.rand(4, generator=g1), torch.rand(4, generator=g2))


def test_flips_are_flips():
    x = _batch()
    out, p = augment_batch(x, generator(0), Augment(hflip=True, vflip=False, rot90=False, gain_jitter=0.0),
                           return_params=True)
    assert 0 < int(p["hflip"].sum()) < len(x)
    for i in range(len(x)):
        want = x[i].flip(-1) if p["hflip"][i] else x[i]                      # left-right: width axis
        assert torch.equal(out[i], want)
        if p["hflip"][i]:
            assert torch.equal(out[i, :, :, 0], x[i, :, :, -1])
    out, p = augment_batch(x, generator(1), Augment(hflip=False, vflip=True, rot90=False, gain_jitter=0.0),
                           return_params=True)
    assert 0 < int(p["vflip"].sum()) < len(x)
    for i in range(len(x)):
        assert torch.equal(out[i], x[i].flip(-2) if p["vflip"][i] else x[i])  # top-bottom: height axis


def test_rotations_are_quarter_turns_and_keep_band_order():
    x = _batch()
    out, p = augment_batch(x, generator(2), Augment(hflip=False, vflip=False, rot90=True, gain_jitter=0.0),
                           return_params=True)
    assert set(p["k"].tolist()) == {0, 1, 2, 3}
    for i in range(len(x)):
        k = int(p["k"][i])
        assert torch.equal(out[i], torch.rot90(x[i], k, dims=(1, 2)))
        for band in range(x.shape[1]):                  # each band stays in its slot, rotated alone
            assert torch.equal(out[i, band], torch.rot90(x[i, band], k, dims=(0, 1)))
        if k == 1:                                       # counter-clockwise: top-right -> top-left
            assert out[i, 0, 0, 0] == x[i, 0, 0, -1]
    # non-square images are only ever turned by 0 or 180 degrees
    xr = _batch(h=4, w=7)
    out, p = augment_batch(xr, generator(2), Augment(hflip=False, vflip=False, rot90=True, gain_jitter=0.0),
                           return_params=True)
    assert set(p["k"].tolist()) <= {0, 2} and out.shape == xr.shape


def test_gain_jitter_is_per_band_and_within_bounds():
    x = torch.ones(256, 6, 4, 4)
    j = 0.2
    out, p = augment_batch(x, generator(4), Augment(hflip=False, vflip=False, rot90=False, gain_jitter=j),
                           return_params=True)
    gain = out[:, :, 0, 0]
    assert torch.allclose(out, gain[:, :, None, None].expand_as(out))          # one factor per (sample, band)
    assert torch.allclose(gain.double(), p["gain"])
    assert gain.min() >= 1 / (1 + j) - 1e-6 and gain.max() <= 1 + j + 1e-6
    assert gain.min() < 1 / (1 + j) + 0.02 and gain.max() > 1 + j - 0.02       # the range is used
    assert float(gain.std(1).mean()) > 0.05                                    # bands differ within a sample
    assert abs(float(torch.log(gain).mean())) < 0.01                           # no bias in log gain
    # the per-band gain commutes with the geometry: applying it first gives the same batch
    x2 = _batch(n=16)
    out2, p2 = augment_batch(x2, generator(5), DEFAULT_AUGMENT, return_params=True)
    for i in range(len(x2)):
        g = x2[i] * p2["gain"][i].float()[:, None, None]
        g = torch.rot90(g, int(p2["k"][i]), dims=(1, 2))
        g = g.flip(-1) if p2["hflip"][i] else g
        g = g.flip(-2) if p2["vflip"][i] else g
        assert torch.allclose(out2[i], g)


def test_seeded_and_recordable():
    x = _batch(n=8)
    a = augment_batch(x, generator(7))
    b = augment_batch(x, generator(7))
    c = augment_batch(x, generator(8))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert Augment.from_dict(DEFAULT_AUGMENT.to_dict()) == DEFAULT_AUGMENT
    assert Augment.from_dict(None) == NO_AUGMENT
    with pytest.raises(BadInput):
        Augment.from_dict({"mixup": 0.2})
    with pytest.raises(BadInput):
        augment_batch(x[0], generator(0))
    assert math.isclose(DEFAULT_AUGMENT.gain_jitter, 0.1)
