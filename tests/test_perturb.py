import numpy as np
import pytest

from drift_edge.perturb import (additive_noise, band_drop, band_gain_jitter, global_gain, shadow,
                                standard_suite)

BANDS = ["blue", "green", "red", "red_edge", "nir", "panchromatic"]


@pytest.fixture
def x():
    return np.random.default_rng(0).uniform(0.05, 0.8, size=(4, 6, 16, 16)).astype(np.float32)


def test_gain_scales_by_its_factor(x):
    np.testing.assert_allclose(global_gain(x, 0.25), x * 0.25, rtol=1e-6)
    np.testing.assert_allclose(global_gain(x, 2.0), x * 2.0, rtol=1e-6)


def test_band_drop_zeroes_exactly_the_named_band(x):
    for b in range(6):
        y = band_drop(x, b)
        assert (y[:, b] == 0).all()
        others = [i for i in range(6) if i != b]
        np.testing.assert_array_equal(y[:, others], x[:, others])
    assert (x > 0).all()  # input untouched


def test_band_jitter_is_per_band_constant_within_bounds(x):
    y = band_gain_jitter(x, np.random.default_rng(1), 0.3)
    g = y / x
    assert np.allclose(g, g[:, :, :1, :1], rtol=1e-5)  # constant over pixels
    assert (g >= 1 / 1.3 - 1e-6).all() and (g <= 1.3 + 1e-6).all()
    assert g[:, :, 0, 0].std() > 0


def test_noise_reaches_the_stated_snr():
    x = np.full((2, 6, 64, 64), 0.5, dtype=np.float32)
    y = additive_noise(x, np.random.default_rng(2), 20.0)
    snr = 10 * np.log10(np.mean(x ** 2) / np.mean((y - x) ** 2))
    assert abs(snr - 20.0) < 0.3
    assert (y >= 0).all()


def test_shadow_darkens_never_brightens(x):
    y = shadow(x, np.random.default_rng(3), 0.8)
    assert (y <= x + 1e-7).all()
    assert (y / x).min() < 0.5  # some region is deeply shaded


def test_suite_names_each_band_and_is_deterministic(x):
    suite = standard_suite(BANDS)
    names = [p.name for p in suite]
    assert names[0] == "clean" and all(f"{b} missing" in names for b in BANDS)
    for p in suite:
        a = p.apply(x, np.random.default_rng(5))
        b = p.apply(x, np.random.default_rng(5))
        np.testing.assert_array_equal(a, b)
        assert a.shape == x.shape and a.dtype == np.float32
