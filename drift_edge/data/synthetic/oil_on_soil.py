"""Oil on soil (sensor ``rededge-p``: blue, green, red, red edge, NIR, panchromatic; classes
``soil``, ``oil``): three clean passes then three oil-addition stages per session."""
from __future__ import annotations

import numpy as np

from ...bands import get_sensor
from .acquisition import (_acquire, _ellipses, _glints, _layout, _patch, _patches, _rngs, _static, _target_extras,
                          _transitions, smooth_field)
from .difficulty import Difficulty, resolve_difficulty

SOIL_REFLECTANCE = np.array([0.09, 0.13, 0.19, 0.23, 0.28], np.float32)   # dry soil, B G R RE NIR
OIL_TRANSMISSION = np.array([0.80, 0.74, 0.48, 0.42, 0.36], np.float32)    # fully oiled / clean ratio
PAN_WEIGHTS = np.array([0.25, 0.35, 0.30, 0.10, 0.0], np.float32)          # pan ~ broadband visible
# log-reflectance change per unit of each patch type, B G R RE NIR
WET_ABSORPTION = np.array([0.55, 0.60, 0.68, 0.74, 0.85], np.float32)      # wet soil: darker, more so at long wavelengths
IRON_OXIDE = np.array([-0.55, -0.30, 0.05, -0.02, -0.18], np.float32)     # Fe3+ charge transfer (blue) and ~900 nm band
ORGANIC = np.array([-0.30, -0.32, -0.34, -0.30, -0.22], np.float32)       # humus: dark, flatter
GREEN_VEGETATION = np.array([0.04, 0.09, 0.05, 0.28, 0.46], np.float32)   # chlorophyll red well, NIR plateau
LITTER = np.array([0.10, 0.14, 0.20, 0.25, 0.30], np.float32)             # dry straw / leaf litter
OIL_SITES = 3                                                               # spills per session (added stage by stage)


def _oil_random(xrng, diff, n_sess, sess, stage_of_seq, seq, oy, ox, h, w, pad, n_stages):
    """Oil thickness [N, H, W] (1 = the reference film of ``OIL_TRANSMISSION``) for the random
    layout: per session up to ``OIL_SITES`` spills anywhere in the frame (they may leave it),
    of random size, elongation and orientation; stage ``s`` shows the first ``s`` spills, grown;
    thickness rises with the stage. A share ``sheen_fraction`` of the sessions are thin sheens
    (thickness 0.08-0.25: weak spectral contrast) spread wider. Spills are on the ground: they
    move with the soil texture between frames."""
    k = OIL_SITES
    cy = xrng.uniform(-0.7, 0.7, (n_sess, k)).astype(np.float32)
    cx = xrng.uniform(-0.7, 0.7, (n_sess, k)).astype(np.float32)
    r0 = xrng.uniform(0.22, 0.45, (n_sess, k)).astype(np.float32)
    aspect = np.exp(xrng.uniform(0.0, np.log(3.0), (n_sess, k))).astype(np.float32)
    angle = xrng.uniform(0, np.pi, (n_sess, k)).astype(np.float32)
    sheen = xrng.random(n_sess) < diff.sheen_fraction
    t_sess = np.where(sheen, xrng.uniform(0.08, 0.25, n_sess), xrng.uniform(0.5, 1.0, n_sess)).astype(np.float32)
    spread = np.where(sheen, 1.4, 1.0).astype(np.float32)
    irregular = smooth_field(xrng, n_sess, h + pad, w + pad, beta=2.5)
    thick_tex = smooth_field(xrng, n_sess, h + pad, w + pad, beta=2.0)
    st = stage_of_seq[seq]                                                 # [N]
    grow = (0.65 + 0.35 * (st / max(n_stages - 1, 1))).astype(np.float32)
    active = np.arange(k)[None] < st[:, None]                              # [N, K]
    rad = r0[sess] * spread[sess][:, None] * grow[:, None] * active
    # the frame sees ground pixel (i + oy, j + ox): ground features move by -offset in the frame
    py, px = 2.0 / max(h - 1, 1), 2.0 / max(w - 1, 1)
    fcy = cy[sess] - (oy[:, None] - pad / 2) * py
    fcx = cx[sess] - (ox[:, None] - pad / 2) * px
    iy = (oy[:, None] + np.arange(h)[None])[:, :, None]
    ix = (ox[:, None] + np.arange(w)[None])[:, None, :]
    mask = _ellipses(h, w, fcy, fcx, rad, aspect[sess], angle[sess], _static(irregular, sess, iy, ix)).max(1)
    t_stage = (0.6 + 0.4 * st / max(n_stages - 1, 1)).astype(np.float32)
    thick = mask * (t_sess[sess] * t_stage)[:, None, None] * np.exp(0.25 * _static(thick_tex, sess, iy, ix))
    thick *= np.exp(0.05 * xrng.standard_normal((len(seq), 1, 1))).astype(np.float32)
    return np.where((st > 0)[:, None, None], thick, 0.0).astype(np.float32), mask, sheen[sess] & (st > 0)


def _soil_nuisances(xrng, diff, n_sess, seq, n_seq, sess, iy, ix, h, w, pad):
    """Per-frame log-reflectance change [N, 5, H, W] (wetness, iron oxide, organic matter),
    vegetation cover [N, H, W] with its spectrum [N, 5], and the wetness [N, H, W]."""
    hp, wp = h + pad, w + pad
    n = len(seq)
    logm = np.zeros((n, 5, h, w), np.float32)
    wet = np.zeros((n, h, w), np.float32)
    if diff.moisture > 0:
        field = np.clip(_patches(xrng, n_sess, hp, wp, 0.05, 0.6, beta=3.0) + _transitions(xrng, n_sess, hp, wp), 0, 1)
        level = xrng.uniform(0.4, 1.0, n_seq).astype(np.float32)           # the ground dries between passes
        wet = diff.moisture * level[seq][:, None, None] * _static(field, sess, iy, ix)
        logm -= wet[:, None] * WET_ABSORPTION[None, :, None, None]
    if diff.minerals > 0:
        for sig in (IRON_OXIDE, ORGANIC):
            amp = (diff.minerals * xrng.uniform(0.0, 1.0, n_sess)).astype(np.float32)
            f = _patches(xrng, n_sess, hp, wp, 0.05, 0.5, beta=2.4) * amp[:, None, None]
            logm += _static(f, sess, iy, ix)[:, None] * sig[None, :, None, None]
    cover = np.zeros((n, h, w), np.float32)
    veg = np.zeros((n, 5), np.float32)
    if diff.vegetation > 0:
        amp = (diff.vegetation * xrng.uniform(0.2, 1.0, n_sess)).astype(np.float32)
        f = _patches(xrng, n_sess, hp, wp, 0.02, 0.35, beta=2.0, sharpness=3.0) * amp[:, None, None]
        green = xrng.uniform(0.0, 1.0, n_sess).astype(np.float32)[:, None]
        spec = green * GREEN_VEGETATION[None] + (1 - green) * LITTER[None]
        cover, veg = _static(f, sess, iy, ix), spec[sess]
    return logm, cover, veg, wet


def oil_on_soil(n_samples: int, size=(32, 32), seed=42, difficulty: Difficulty | str | None = None,
                oil_stages: int = 3, clean_sequences: int = 3, session_offset: int = 0):
    """Returns ``X [N, 6, H, W]`` float32 reflectance-scaled, ``y`` int64, ``sequences`` (str),
    and a dict with per-sample ``stage``, ``session`` and ``gain``.

    A session is ``clean_sequences`` passes over the clean soil (static and flying modes)
    followed by ``oil_stages`` successive oil additions; with the defaults the two classes
    are balanced. ``session_offset`` numbers the sessions from there (chunked generation)."""
    diff = resolve_difficulty(difficulty)
    rng, xrng = _rngs(seed)
    hard = diff.scene_nuisances
    h, w = size
    per_sess = clean_sequences + oil_stages
    n_seq, n_sess, seq = _layout(n_samples, diff.frames_per_sequence, per_sess)
    sess_of_seq = np.arange(n_seq) // per_sess
    stage_of_seq = np.maximum(np.arange(n_seq) % per_sess - clean_sequences + 1, 0)
    n_stages = oil_stages + 1
    sess, stage = sess_of_seq[seq], stage_of_seq[seq]
    n = n_samples
    # soil: per-session spectrum (soil type, moisture) and texture (shared by the session's frames,
    # shifted a few pixels per frame), brightness texture mostly common to all bands
    spec = SOIL_REFLECTANCE[None] * np.exp(rng.normal(0, 0.12, (n_sess, 5))).astype(np.float32)
    spec *= np.exp(rng.normal(0, 0.15, (n_sess, 1))).astype(np.float32)
    pad = 4
    tex = smooth_field(rng, n_sess, h + pad, w + pad, beta=2.2)
    oy, ox = rng.integers(0, pad + 1, n), rng.integers(0, pad + 1, n)
    iy = (oy[:, None] + np.arange(h)[None])[:, :, None]
    ix = (ox[:, None] + np.arange(w)[None])[:, None, :]
    tex_n = tex[sess[:, None, None], iy, ix]
    band_tex = 0.04 * smooth_field(rng, n, h, w, beta=1.5)
    soil = spec[sess][:, :, None, None] * np.exp(0.18 * tex_n[:, None] + band_tex[:, None])
    # oil: grows with stage in area and thickness; geometry fixed per (session, stage) sequence
    frac = stage_of_seq / max(n_stages - 1, 1)
    radius_seq = np.where(stage_of_seq > 0, 0.22 + 0.38 * frac, 0.0).astype(np.float32)
    thick_seq = np.where(stage_of_seq > 0, 0.55 + 0.45 * frac, 0.0).astype(np.float32)
    seq_rng = np.random.default_rng(rng.integers(2 ** 63))
    wet, sheen = None, np.zeros(n, bool)
    if not hard:
        blob_seq = _patch(seq_rng, n_seq, h, w, 0.3, np.maximum(radius_seq, 1e-3))
        mask = blob_seq[seq] * (stage > 0)[:, None, None]
        blob = blob_seq[seq] * thick_seq[seq][:, None, None]
        blob = np.clip(blob * (1.0 + 0.05 * rng.standard_normal((n, 1, 1))), 0, 1).astype(np.float32)
        blob[stage == 0] = 0.0
        s5 = soil * (1.0 - blob[:, None] * (1.0 - OIL_TRANSMISSION[None, :, None, None]))
    else:
        rng.standard_normal((n, 1, 1))                 # keep the original stream aligned
        logm, cover, veg, wet = _soil_nuisances(xrng, diff, n_sess, seq, n_seq, sess, iy, ix, h, w, pad)
        soil = soil * np.exp(logm)
        if diff.vegetation > 0:
            vtex = np.exp(0.25 * smooth_field(xrng, n, h, w, beta=1.2))[:, None]
            soil = (1 - cover[:, None]) * soil + cover[:, None] * veg[:, :, None, None] * vtex
        if diff.layout == "random":
            thick, mask, sheen = _oil_random(xrng, diff, n_sess, sess, stage_of_seq, seq, oy, ox, h, w, pad, n_stages)
        else:
            blob_seq = _patch(seq_rng, n_seq, h, w, 0.3, np.maximum(radius_seq, 1e-3))
            mask = blob_seq[seq] * (stage > 0)[:, None, None]
            thick = (mask * thick_seq[seq][:, None, None]).astype(np.float32)
        # Beer-Lambert film; oil type (crude / used motor oil) varies per session
        kind = np.exp(xrng.uniform(np.log(0.8), np.log(1.25), (n_sess, 1)) + xrng.normal(0, 0.04, (n_sess, 5)))
        log_t = (np.log(OIL_TRANSMISSION)[None] * kind).astype(np.float32)[sess]
        s5 = soil * np.exp(thick[:, None] * log_t[:, :, None, None])
        wet = np.clip(wet + 0.8 * mask, 0.0, 1.0)      # wet and oily ground is specular
    pan = np.tensordot(PAN_WEIGHTS, s5, axes=([0], [1]))[:, None]
    scene = np.concatenate([s5, pan], axis=1).astype(np.float32)
    glint = _glints(xrng, wet, diff.glints) if hard and diff.glints > 0 else None
    x, g = _acquire(rng, scene, seq, n_seq, diff, xrng=xrng if hard else None,
                    wavelengths=get_sensor("rededge-p").wavelengths_nm, glint=glint)
    y = (stage > 0).astype(np.int64)
    gs = sess + session_offset
    sequences = np.array([f"session{s:03d}/seq{q % per_sess}-stage{t}" for s, q, t in zip(gs, seq, stage)])
    return x, y, sequences, {"stage": stage, "session": gs, "gain": g, **_target_extras(mask, sheen)}
