import pytest
import torch

from drift_edge.bands import (BandRatios, NIR10, REDEDGE_P, all_ordered_pairs, get_sensor,
                              pair_names, parse_pairs, validate_pairs)


def test_sensors_describe_the_papers_cameras():
    assert REDEDGE_P.n_bands == 6
    assert REDEDGE_P.band_names[4] == "nir" and REDEDGE_P.wavelengths_nm[4] == 842.0
    assert NIR10.n_bands == 10
    assert NIR10.wavelengths_nm[0] == 713.0 and NIR10.wavelengths_nm[-1] == 920.0
    with pytest.raises(ValueError, match="valid sensors"):
        get_sensor("landsat")


def test_all_ordered_pairs_count_and_order():
    pairs = all_ordered_pairs(6)
    assert len(pairs) == 30 == 6 * 5
    assert pairs[:6] == [(0, 1), (0, 2), (0, 3), (0, 4), (0, 5), (1, 0)]
    assert len(set(pairs)) == 30 and all(p != q for p, q in pairs)
    assert len(all_ordered_pairs(10)) == 90
    assert pair_names(pairs[:2]) == ["B1/B2", "B1/B3"]


def test_ratio_values_follow_equation_2_in_pair_order():
    x = torch.tensor([1.0, 2.0, 4.0]).view(1, 3, 1, 1).expand(1, 3, 2, 2).contiguous()
    r = BandRatios([(2, 0), (0, 2), (1, 2)], eps=1e-3, clamp=None)(x)
    assert r.shape == (1, 3, 2, 2)
    torch.testing.assert_close(r[0, :, 0, 0], torch.tensor([4 / 1.001, 1 / 4.001, 2 / 4.001]))


def test_ratios_are_gain_invariant():
    x = torch.rand(2, 6, 8, 8) + 0.1
    g = torch.tensor([0.3, 0.3, 0.3, 0.3, 0.3, 0.3]).view(1, 6, 1, 1)
    m = BandRatios(all_ordered_pairs(6), eps=1e-9, clamp=None)
    torch.testing.assert_close(m(x), m(x * g), rtol=1e-4, atol=1e-5)


def test_dark_pixels_are_finite_and_clamped():
    x = torch.zeros(1, 6, 4, 4)
    x[0, 0] = 1.0  # bright numerator over a black denominator
    r = BandRatios(all_ordered_pairs(6), eps=1e-3, clamp=50.0)(x)
    assert torch.isfinite(r).all()
    assert r.max() == 50.0 and r.min() == 0.0
    neg = BandRatios(all_ordered_pairs(6))(-torch.ones(1, 6, 2, 2))
    assert torch.isfinite(neg).all() and (neg == 0).all()


@pytest.mark.parametrize("bad", [[], [(0, 0)], [(0, 9)], [(0, 1), (0, 1)], [(1,)]])
def test_bad_pairs_raise(bad):
    with pytest.raises(ValueError):
        validate_pairs(bad, 6)


def test_parse_pairs():
    assert parse_pairs("4/2,4/0", 6) == [(4, 2), (4, 0)]
    assert len(parse_pairs("all", 6)) == 30
    with pytest.raises(ValueError, match="p/q"):
        parse_pairs("4-2", 6)


def test_bad_eps_and_clamp():
    with pytest.raises(ValueError, match="eps"):
        BandRatios([(0, 1)], eps=0.0)
    with pytest.raises(ValueError, match="clamp"):
        BandRatios([(0, 1)], clamp=-1.0)
