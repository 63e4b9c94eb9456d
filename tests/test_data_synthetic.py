import dataclasses

import numpy as np
import pytest

from drift_edge.bands import get_sensor
from drift_edge.data import load_split, normalization_stats
from drift_edge.data.synthetic import (EASY, HARD, LIGHTS, Difficulty, best_threshold, chunk_size, difficulty_record,
                                       generate, generate_side, generate_split, ratio_rule_baseline, ratio_statistics,
                                       regenerate, resolve_difficulty, rule_accuracy)
from drift_edge.data.synthetic.acquisition import _shift_bands
from drift_edge.data.synthetic.water_on_grass import _grass_reflectance, _light_shape
from drift_edge.errors import BadInput
from drift_edge.models import make_config

CLEAN = dataclasses.replace(EASY, gain_range=(1.0, 1.0), band_gain_jitter=0.0, frame_gain_jitter=0.0,
                            shadow_strength=0.0, noise=0.0, shot_noise=0.0)
BAND = {n: i for i, n in enumerate(get_sensor("rededge-p").band_names)}


@pytest.mark.parametrize("difficulty", ["easy", "hard"])
@pytest.mark.parametrize("sensor,n_bands,names", [("rededge-p", 6, ["soil", "oil"]), ("nir-10", 10, ["dry", "wet"])])
def test_shapes_determinism_and_quantisation(sensor, n_bands, names, difficulty):
    x, y, seqs, cn, ex = generate(sensor, 100, (32, 32), seed=3, difficulty=difficulty)
    assert x.shape == (100, n_bands, 32, 32) and x.dtype == np.float32
    assert y.dtype == np.int64 and set(np.unique(y)) == {0, 1} and cn == names
    assert len(seqs) == 100 and len(set(seqs)) < 100           # frames grouped into sequences
    assert 0.0 <= x.min() and x.max() <= 1.0
    dn = x * 65535.0
    assert np.allclose(dn, np.rint(dn), atol=1e-2)              # 16-bit quantisation
    x2, y2, s2, _, _ = generate(sensor, 100, (32, 32), seed=3, difficulty=difficulty)
    assert np.array_equal(x, x2) and np.array_equal(y, y2) and np.array_equal(seqs, s2)
    x3, _, _, _, _ = generate(sensor, 100, (32, 32), seed=4, difficulty=difficulty)
    assert not np.array_equal(x, x3)
    # every sequence has one label; classes are balanced by design
    for s in np.unique(seqs):
        assert len(np.unique(y[seqs == s])) == 1
    assert abs(y.mean() - 0.5) < 0.15
    assert ex["difficulty"] == difficulty and ex["cover"].shape == (100,) and ex["centre"].shape == (100, 2)
    assert (ex["cover"][y == 0] == 0).all() and np.isnan(ex["centre"][y == 0]).all()


# Fingerprints of the original (pre-issue-15) generator, recorded from it: ``easy`` must keep
# producing exactly these scenes so that checkpoints trained on them can regenerate their data.
ORIGINAL = {"rededge-p": (987537904, 2070, 5694, 24, "session001/seq1-stage0"),
            "nir-10": (2409204396, 6024, 1088, 24, "group001-led/seq1-T0")}


@pytest.mark.parametrize("sensor", sorted(ORIGINAL))
def test_easy_reproduces_the_original_generator(sensor):
    x, y, seqs, _, _ = generate(sensor, 60, (16, 16), seed=11, difficulty="easy")
    dn = np.rint(x * 65535.0).astype(np.int64)
    total, first, last, n_pos, last_seq = ORIGINAL[sensor]
    assert abs(int(dn.sum()) - total) <= 64                      # allow a few FFT-rounding DN flips
    assert int(dn[0, 0, 0, 0]) == first and int(dn[-1, -1, -1, -1]) == last
    assert int(y.sum()) == n_pos and seqs[-1] == last_seq


def test_difficulty_names_records_and_validation():
    assert resolve_difficulty(None) == HARD == Difficulty() and resolve_difficulty("easy") == EASY
    assert not EASY.scene_nuisances and HARD.scene_nuisances
    assert difficulty_record(EASY) == "easy" and difficulty_record(HARD) == "hard"
    custom = dataclasses.replace(HARD, glints=0.0)
    rec = difficulty_record(custom)
    assert isinstance(rec, dict) and resolve_difficulty(rec) == custom
    assert Difficulty.from_dict(HARD.to_dict()) == HARD
    for bad in ("medium", {"fog": 1.0}, 3):
        with pytest.raises(BadInput):
            resolve_difficulty(bad)
    with pytest.raises(BadInput):
        Difficulty(layout="spiral")
    with pytest.raises(BadInput):
        Difficulty(vignetting=-0.1)
    # a recorded custom difficulty regenerates the same data
    a = generate("rededge-p", 48, (16, 16), seed=5, difficulty=custom)
    b = generate("rededge-p", 48, (16, 16), seed=5, difficulty=a[4]["difficulty"])
    assert np.array_equal(a[0], b[0])


def test_oil_darkens_red_and_nir_more_than_blue_and_green():
    x, y, seqs, _, ex = generate("rededge-p", 96, (32, 32), seed=0, difficulty=CLEAN)
    sess, stage = ex["session"], ex["stage"]
    ratios = []
    for s in np.unique(sess):
        clean = x[(sess == s) & (stage == 0)].mean((0, 2, 3))
        oiled = x[(sess == s) & (stage == stage.max())].mean((0, 2, 3))
        ratios.append(oiled / clean)
    r = np.mean(ratios, 0)
    assert max(r[BAND["red"]], r[BAND["nir"]]) < min(r[BAND["blue"]], r[BAND["green"]])
    assert r[BAND["nir"]] < 0.9                                   # oil is clearly visible in NIR
    # patches grow over the stages
    dark = [1 - x[(stage == t)][:, BAND["nir"]].mean() / x[stage == 0][:, BAND["nir"]].mean()
            for t in range(1, stage.max() + 1)]
    assert dark == sorted(dark)


def test_default_gain_makes_raw_intensity_unreliable():
    x, y, _, _, ex = generate("rededge-p", 480, (32, 32), seed=1)
    g = ex["gain"]
    assert g.mean(1).max() / g.mean(1).min() > 3.0
    level = x.mean((1, 2, 3))
    # best single threshold on mean brightness: far from separating the classes
    assert best_threshold(level, y)[2] < 0.75


def test_difficulty_knobs_change_variability():
    hard = generate("rededge-p", 64, (32, 32), seed=2)[0].mean((1, 2, 3)).std()
    easy = generate("rededge-p", 64, (32, 32), seed=2, difficulty=CLEAN)[0].mean((1, 2, 3)).std()
    assert hard > 2 * easy


# --- each hard knob does what its name says (compared on clean-soil frames with the same
# original stream: the knobs draw from their own stream, so the rest of the scene is unchanged)
def _clean_frames(**knobs):
    x0, _, _, _, ex = generate("rededge-p", 96, (32, 32), seed=9, difficulty=CLEAN)
    x1, _, _, _, _ = generate("rededge-p", 96, (32, 32), seed=9, difficulty=dataclasses.replace(CLEAN, **knobs))
    keep = ex["stage"] == 0
    return x0[keep].astype(np.float64), x1[keep].astype(np.float64)


def test_moisture_darkens_more_at_long_wavelengths_and_varies_in_space():
    x0, x1 = _clean_frames(moisture=0.8)
    d = np.log(x1 + 1e-6) - np.log(x0 + 1e-6)                   # log change per band and pixel
    assert d.max() < 1e-3                                        # wet soil is never brighter
    wet = d[:, BAND["blue"]] < -0.05
    assert wet.mean() > 0.05
    assert (d[:, BAND["nir"]][wet] < d[:, BAND["blue"]][wet]).mean() > 0.99   # NIR/blue drops where wet
    assert np.std(d[:, BAND["nir"]] - d[:, BAND["blue"]], axis=(1, 2)).mean() > 0.02   # not constant in the image


def test_mineral_and_vegetation_patches_change_ratios_locally():
    x0, x1 = _clean_frames(minerals=0.6)
    d = np.log(x1 + 1e-6) - np.log(x0 + 1e-6)
    red_blue = d[:, BAND["red"]] - d[:, BAND["blue"]]           # iron oxide: red up relative to blue
    assert red_blue.max() > 0.1 and np.std(red_blue, axis=(1, 2)).max() > 0.05
    x0, x1 = _clean_frames(vegetation=0.45)
    d = np.log(x1 + 1e-6) - np.log(x0 + 1e-6)
    nir_red = d[:, BAND["nir"]] - d[:, BAND["red"]]
    assert nir_red.max() > 0.3 and np.std(nir_red, axis=(1, 2)).max() > 0.05


def test_shadow_tint_darkens_long_wavelengths_only_in_shadow():
    base = dataclasses.replace(CLEAN, shadow_strength=0.5)
    x0, _, _, _, ex = generate("rededge-p", 48, (32, 32), seed=4, difficulty=base)
    x1, _, _, _, _ = generate("rededge-p", 48, (32, 32), seed=4, difficulty=dataclasses.replace(base, shadow_tint=0.4))
    x0, x1 = x0[ex["stage"] == 0], x1[ex["stage"] == 0]           # clean soil: the rest of the scene is equal
    assert np.array_equal(x0[:, BAND["blue"]], x1[:, BAND["blue"]])   # the shortest band is the reference
    d = np.log(x1[:, BAND["nir"]] + 1e-6) - np.log(x0[:, BAND["nir"]] + 1e-6)
    dark = 1.0 - x0[:, BAND["blue"]] / np.maximum(x0[:, BAND["blue"]].max((1, 2), keepdims=True), 1e-6)
    assert d.max() < 1e-3 and d.min() < -0.05
    assert np.corrcoef(d.ravel(), dark.ravel())[0, 1] < -0.2        # darker where the shade is deeper


def test_vignetting_is_radial_and_differs_per_band():
    x0, x1 = _clean_frames(vignetting=0.35)
    v = (x1 / np.maximum(x0, 1e-6)).mean(0)                      # [B, H, W] falloff averaged over frames
    centre, corners = v[:, 14:18, 14:18].mean((1, 2)), v[:, [0, 0, -1, -1], [0, -1, 0, -1]].mean(1)
    assert (v <= 1.0 + 1e-3).all() and (centre > corners).all()
    assert np.ptp(corners) > 0.02                                # one lens per band: the falloff differs


def test_shift_bands_is_a_translation():
    rng = np.random.default_rng(0)
    img = rng.random((2, 3, 8, 9)).astype(np.float32)
    dy = np.array([[1, 0, 0], [0, 2, 0]], np.float32)
    dx = np.array([[0, 1, 0], [0, 0, -1]], np.float32)
    out = _shift_bands(img, dy, dx)
    assert np.allclose(out[0, 0, :-1], img[0, 0, 1:]) and np.allclose(out[0, 1, :, :-1], img[0, 1, :, 1:])
    assert np.allclose(out[0, 2], img[0, 2]) and np.allclose(out[1, 1, :-2], img[1, 1, 2:])
    assert np.allclose(out[1, 2, :, 1:], img[1, 2, :, :-1])
    ramp = np.broadcast_to(np.arange(9, dtype=np.float32), (1, 1, 8, 9)).copy()   # sub-pixel: ramp + shift
    half = _shift_bands(ramp, np.zeros((1, 1), np.float32), np.full((1, 1), 0.3, np.float32))
    assert np.allclose(half[0, 0, :, :-1], ramp[0, 0, :, :-1] + 0.3, atol=1e-5)


def test_misregistration_moves_bands_apart():
    x0, x1 = _clean_frames(misregistration_px=1.5)
    assert np.allclose(x0.mean((2, 3)), x1.mean((2, 3)), rtol=0.02)   # the content is only moved
    assert np.abs(x1 - x0).mean() > 0.003
    # band-to-band high-frequency mismatch grows: gradients of log(red/blue) get stronger
    def grad(x):
        lr = np.log(x[:, BAND["red"]] + 1e-6) - np.log(x[:, BAND["blue"]] + 1e-6)
        return np.abs(np.diff(lr, axis=-1)).mean()
    assert grad(x1) > 1.05 * grad(x0)


def test_glints_saturate_some_bands_on_wet_ground():
    x0, x1 = _clean_frames(glints=30.0, moisture=0.8)
    assert (x0 >= 1.0).sum() == 0
    sat = x1 >= 1.0
    pix = sat.any(1)
    assert pix.sum() > 0
    assert (sat.sum(1)[pix] < x1.shape[1]).any()               # some bands saturate, not all of them


def test_random_layout_varies_position_size_and_thickness():
    _, y, _, _, ez = generate("rededge-p", 960, (32, 32), seed=1, difficulty="easy")
    _, yh, _, _, eh = generate("rededge-p", 960, (32, 32), seed=1)
    oil_e, oil_h = ez["centre"][y == 1], eh["centre"][yh == 1]
    assert np.abs(oil_e).max() < 0.45                             # easy: always near the centre
    assert np.nanmax(np.abs(oil_h)) > 0.6 and np.nanstd(oil_h, 0).min() > 0.25
    cov = eh["cover"][yh == 1]
    assert np.quantile(cov, 0.1) < 0.05 and np.quantile(cov, 0.9) > 0.2
    assert 0.05 < eh["sheen"][yh == 1].mean() < 0.6 and not eh["sheen"][yh == 0].any()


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


# --- separate train and test sides ----------------------------------------------------------
def test_generate_split_sides_are_disjoint_reproducible_and_nested():
    assert chunk_size() == 144 and chunk_size("easy") == 288    # 6 sessions of 6 sequences
    sp = generate_split("rededge-p", 96, 336, (16, 16), seed=3)
    tr, te = sp.train_idx, sp.test_idx
    assert len(tr) == 96 and len(te) == 336 and len(sp.y) == 432 and sp.x.shape == (432, 6, 16, 16)
    assert not set(sp.sequences[tr]) & set(sp.sequences[te])
    sess = [{s.split("/")[1] for s in sp.sequences[i]} for i in (tr, te)]
    assert all(s.startswith("session") for s in sess[0] | sess[1])
    assert (sp.extras["side"][tr] == "train").all() and (sp.extras["side"][te] == "test").all()
    assert abs(sp.y[te].mean() - 0.5) < 0.1 and sp.class_names == ["soil", "oil"]
    # the train side does not depend on the test size; a larger test side extends the smaller
    sp2 = generate_split("rededge-p", 96, 48, (16, 16), seed=3)
    assert np.array_equal(sp2.x[sp2.train_idx], sp.x[tr])
    assert np.array_equal(sp2.x[sp2.test_idx], sp.x[te][:48]) and np.array_equal(sp2.sequences, np.concatenate(
        [sp.sequences[tr], sp.sequences[te][:48]]))
    # and the spec regenerates it exactly; other seeds give other data
    again = regenerate(sp.spec)
    assert np.array_equal(again.x, sp.x) and np.array_equal(again.y, sp.y)
    assert sp.spec["difficulty"] == "hard" and "difficulty=hard" in sp.source
    assert not np.array_equal(generate_split("rededge-p", 96, 48, (16, 16), seed=4).x[:96], sp.x[tr])
    with pytest.raises(BadInput):
        regenerate({**sp.spec, "generator_version": 1})
    with pytest.raises(BadInput):
        generate_split("rededge-p", 0, 10)
    # one side alone is the same as that side of the split
    xs, ys, qs, names, es = generate_side("rededge-p", "test", 336, (16, 16), seed=3)
    assert np.array_equal(xs, sp.x[te]) and np.array_equal(qs, sp.sequences[te]) and es["difficulty"] == "hard"


def test_generate_split_water_keeps_lights_balanced():
    sp = generate_split("nir-10", 96, 576, (16, 16), seed=1, difficulty="easy")
    lights = sp.extras["light"][sp.test_idx]
    counts = [int((lights == li).sum()) for li in LIGHTS]
    assert max(counts) == min(counts) and len(set(sp.sequences[sp.test_idx])) == 72


# --- single-ratio rules ----------------------------------------------------------------------
def test_best_threshold_by_hand():
    s = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    y = np.array([0, 0, 1, 0, 1, 1])
    t, sign, acc = best_threshold(s, y)
    assert sign == 1 and acc == pytest.approx(5 / 6) and (0.2 < t < 0.3 or 0.4 < t < 0.5)
    assert rule_accuracy(s, y, t, sign) == pytest.approx(acc)
    t, sign, acc = best_threshold(-s, y)                         # the other polarity
    assert sign == -1 and acc == pytest.approx(5 / 6)
    assert best_threshold(np.ones(4), np.array([0, 1, 1, 1]))[2] == 0.75   # ties cannot be split
    st = ratio_statistics(np.ones((2, 3, 8, 8), np.float32))
    assert len(st["pairs"]) == 6 and np.allclose(st["mean"], 0) and np.allclose(st["contrast"], 0)


def _rules(sensor, difficulty):
    sp = generate_split(sensor, 576, 1152, (32, 32), seed=42, difficulty=difficulty)
    tr, te = sp.train_idx, sp.test_idx
    rows = ratio_rule_baseline(sp.x[tr], sp.y[tr], sp.x[te], sp.y[te])
    return {stat: max(r["test_accuracy"] for r in rows if r["statistic"] == stat) for stat in ("mean", "contrast")}, rows


def test_no_single_ratio_rule_solves_the_hard_scenes_but_easy_oil_is_solved():
    easy, rows = _rules("rededge-p", "easy")
    assert easy["contrast"] > 0.95                               # the flaw of issue 15, kept as "easy"
    assert all(0.0 <= r["test_accuracy"] <= 1.0 and r["oracle_test_accuracy"] >= r["test_accuracy"] - 1e-12
               for r in rows)
    hard, _ = _rules("rededge-p", "hard")
    assert max(hard.values()) <= 0.85, hard


def test_no_single_ratio_rule_solves_hard_water_on_grass():
    hard, _ = _rules("nir-10", "hard")
    assert max(hard.values()) <= 0.85, hard


def test_load_split_and_stats_follow_the_model_config():
    cfg = make_config("drift", "tiny")
    x, y, info = load_split("synthetic", cfg, "train", n_samples=96, n_test=48)
    xt, yt, it = load_split("synthetic", cfg, "test", n_samples=96, n_test=48)
    assert x.shape[1:] == (6, 32, 32) and (len(x), len(xt)) == (96, 48) and info["n_total"] == 144
    assert info["spec"] == it["spec"] and info["spec"]["difficulty"] == "hard"   # sides of one split
    assert not set(info["sequences"]) & set(it["sequences"])
    assert info["class_names"] == ["soil", "oil"]
    st = normalization_stats(x, cfg)
    assert np.allclose(st["band_mean"], x.mean((0, 2, 3)), rtol=1e-4)
    assert len(st["ratio_mean"]) == 30 and min(st["ratio_std"]) > 0
    cfg10 = make_config("ratio-only", "tiny", sensor="nir-10")
    x10, _, i10 = load_split("synthetic", cfg10, "test", n_samples=96, n_test=48)
    assert x10.shape[1] == 10 and i10["class_names"] == ["dry", "wet"]


@pytest.mark.slow
def test_tiny_drift_learns_the_hard_scenes():
    """A briefly trained tiny DRIFT (6 epochs on ~980 hard samples, ~20 s of one core) is far
    above chance on 960 held-out hard samples of other sessions: measured 0.65 (data seed 42;
    0.68 with data seed 7). The full recipe on more data reaches ~0.8 (see the issue-15 notes)."""
    import torch

    from drift_edge.retention import wilson_interval
    from drift_edge.train import evaluate_arrays, prepare_arrays, recipe_for, train_model

    torch.set_num_threads(1)
    cfg = make_config("drift", "tiny")
    x, y, seqs, names, _ = generate(cfg.sensor, 1536, cfg.input_size, seed=42)
    prepared = prepare_arrays(x, y, seqs, names, cfg, source="synthetic:oil-on-soil(hard,n=1536,seed=42)")
    model, meta = train_model("drift", "tiny", recipe=recipe_for("drift", "tiny", epochs=6), prepared=prepared,
                              progress=False)
    xt, yt, _, _, _ = generate_side(cfg.sensor, "test", 960, cfg.input_size, seed=42)
    acc = evaluate_arrays(model, xt, yt)["accuracy"]
    lo, _ = wilson_interval(round(acc * len(yt)), len(yt))
    assert acc >= 0.6 and lo > 0.55, (acc, meta["metrics"]["accuracy"])
