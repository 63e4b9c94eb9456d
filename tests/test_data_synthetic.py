import numpy as np
import pytest

from drift_edge.bands import get_sensor
from drift_edge.data import load_split, normalization_stats
from drift_edge.data.synthetic import (Difficulty, LIGHTS, _grass_reflectance, _light_shape, generate)
from drift_edge.models import make_config

CLEAN = Difficulty(gain_range=(1.0, 1.0), band_gain_jitter=0.0, frame_gain_jitter=0.0, shadow_strength=0.0,
                   noise=0.0, shot_noise=0.0)


@pytest.mark.parametrize("sensor,n_bands,names", [("rededge-p", 6, ["soil", "oil"]), ("nir-10", 10, ["dry", "wet"])])
def test_shapes_determinism_and_quantisation(sensor, n_bands, names):
    x, y, seqs, cn, _ = generate(sensor, 100, (32, 32), seed=3)
    assert x.shape == (100, n_bands, 32, 32) and x.dtype == np.float32
    assert y.dtype == np.int64 and set(np.unique(y)) == {0, 1} and cn == names
    assert len(seqs) == 100 and len(set(seqs)) < 100           # frames grouped into sequences
    assert 0.0 <= x.min() and x.max() <= 1.0
    dn = x * 65535.0
    assert np.allclose(dn, np.rint(dn), atol=1e-2)              # 16-bit quantisation
    x2, y2, s2, _, _ = generate(sensor, 100, (32, 32), seed=3)
    assert np.array_equal(x, x2) and np.array_equal(y, y2) and np.array_equal(seqs, s2)
    x3, _, _, _, _ = generate(sensor, 100, (32, 32), seed=4)
    assert not np.array_equal(x, x3)
    # every sequence has one label; classes are balanced by design
    for s in np.unique(seqs):
        assert len(np.unique(y[seqs == s])) == 1
    assert abs(y.mean() - 0.5) < 0.15


def test_oil_darkens_red_and_nir_more_than_blue_and_green():
    x, y, seqs, _, ex = generate("rededge-p", 96, (32, 32), seed=0, difficulty=CLEAN)
    sess, stage = ex["session"], ex["stage"]
    band = {n: i for i, n in enumerate(get_sensor("rededge-p").band_names)}
    ratios = []
    for s in np.unique(sess):
        clean = x[(sess == s) & (stage == 0)].mean((0, 2, 3))
        oiled = x[(sess == s) & (stage == stage.max())].mean((0, 2, 3))
        ratios.append(oiled / clean)
    r = np.mean(ratios, 0)
    assert max(r[band["red"]], r[band["nir"]]) < min(r[band["blue"]], r[band["green"]])
    assert r[band["nir"]] < 0.9                                   # oil is clearly visible in NIR
    # patches grow over the stages
    dark = [1 - x[(stage == t)][:, band["nir"]].mean() / x[stage == 0][:, band["nir"]].mean()
            for t in range(1, stage.max() + 1)]
    assert dark == sorted(dark)


def test_default_gain_makes_raw_intensity_unreliable():
    x, y, _, _, ex = generate("rededge-p", 480, (32, 32), seed=1)
    g = ex["gain"]
    assert g.mean(1).max() / g.mean(1).min() > 3.0
    level = x.mean((1, 2, 3))
    # best single threshold on mean brightness: far from separating the classes
    best = max(max(np.mean((level > t) == y), np.mean((level <= t) == y)) for t in np.quantile(level, np.linspace(0, 1, 41)))
    assert best < 0.75


def test_difficulty_knobs_change_variability():
    hard = generate("rededge-p", 64, (32, 32), seed=2)[0].mean((1, 2, 3)).std()
    easy = generate("rededge-p", 64, (32, 32), seed=2, difficulty=CLEAN)[0].mean((1, 2, 3)).std()
    assert hard > 2 * easy


def test_water_on_grass_peak_light_sources_and_thermal_drop():
    wl = np.array(get_sensor("nir-10").wavelengths_nm)
    refl = _grass_reflectance(wl)
    assert abs(wl[int(np.argmax(refl))] - 897) < 15
    led, hal = _light_shape("led", wl), _light_shape("halogen", wl)
    assert led[0] > led[-1] and hal[-1] > hal[0]
    x, y, seqs, _, ex = generate("nir-10", 192, (32, 32), seed=0, difficulty=CLEAN)
    assert set(ex["light"]) == set(LIGHTS)
    nir = x[:, -3:].mean((1, 2, 3))
    means = [nir[ex["time"] == t].mean() for t in range(4)]
    assert means[0] > means[1] > means[2] > means[3]             # T1 < T2 < T3 decrease


def test_load_split_and_stats_follow_the_model_config():
    cfg = make_config("drift", "tiny")
    x, y, info = load_split("synthetic", cfg, "train", n_samples=96)
    xt, yt, it = load_split("synthetic", cfg, "test", n_samples=96)
    assert x.shape[1:] == (6, 32, 32) and len(x) + len(xt) == 96 == info["n_total"]
    assert not set(info["sequences"]) & set(it["sequences"])
    assert info["class_names"] == ["soil", "oil"]
    st = normalization_stats(x, cfg)
    assert np.allclose(st["band_mean"], x.mean((0, 2, 3)), rtol=1e-4)
    assert len(st["ratio_mean"]) == 30 and min(st["ratio_std"]) > 0
    cfg10 = make_config("ratio-only", "tiny", sensor="nir-10")
    x10, _, i10 = load_split("synthetic", cfg10, "test", n_samples=96)
    assert x10.shape[1] == 10 and i10["class_names"] == ["dry", "wet"]
