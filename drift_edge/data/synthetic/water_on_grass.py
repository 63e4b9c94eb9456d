"""Water on grass (sensor ``nir-10``, a 10-band NIR camera 713-920 nm; classes ``dry``, ``wet``):
grass under sunlight, LED or halogen light, hot water lowering its NIR response over time."""
from __future__ import annotations

import numpy as np

from ...bands import get_sensor
from ...errors import BadInput
from .acquisition import (_acquire, _ellipses, _glints, _layout, _patch, _patches, _rngs, _target_extras,
                          _transitions, smooth_field)
from .difficulty import Difficulty, resolve_difficulty

LIGHTS = ("sunlight", "led", "halogen")


def _light_shape(name: str, wl: np.ndarray) -> np.ndarray:
    """Relative spectral power of the source over the camera's bands (mean 1)."""
    if name == "sunlight":      # gently falling, with the O2 A-band dip at 760 nm
        s = 1.0 - 0.35 * (wl - 713) / 207 - 0.45 * np.exp(-0.5 * ((wl - 761) / 6.0) ** 2)
    elif name == "led":         # phosphor white LED: little NIR, steeply falling
        s = np.exp(-(wl - 713) / 70.0)
    elif name == "halogen":     # ~2900 K blackbody: rising through the NIR
        c2 = 1.4388e7           # nm K
        s = wl ** -5 / (np.exp(c2 / (wl * 2900.0)) - 1.0)
    else:
        raise BadInput(f"unknown light source {name!r}")
    return (s / s.mean()).astype(np.float32)


def _grass_reflectance(wl: np.ndarray) -> np.ndarray:
    edge = 0.06 + 0.40 / (1.0 + np.exp(-(wl - 722.0) / 11.0))   # red edge into the NIR plateau
    peak = 0.05 * np.exp(-0.5 * ((wl - 897.0) / 22.0) ** 2)       # the paper's peak near 897 nm
    return (edge + peak).astype(np.float32)


def _dry_grass_reflectance(wl: np.ndarray) -> np.ndarray:
    """Senescent grass: red edge shifted to shorter wavelengths, lower, flatter plateau."""
    return (0.12 + 0.22 / (1.0 + np.exp(-(wl - 705.0) / 14.0)) + 0.02 * (wl - 713) / 207).astype(np.float32)


def _bare_soil_nir(wl: np.ndarray) -> np.ndarray:
    return (0.24 + 0.05 * (wl - 713) / 207).astype(np.float32)


WATER_DROP = {0: 0.0, 1: 0.10, 2: 0.18, 3: 0.28}   # relative NIR decrease at T1, T2, T3


def water_on_grass(n_samples: int, size=(32, 32), seed=42, difficulty: Difficulty | str | None = None,
                   dry_sequences: int = 3, session_offset: int = 0):
    """Returns ``X [N, 10, H, W]``, ``y`` (0 dry, 1 wet), ``sequences``, and a dict with
    per-sample ``time`` (0 before, 1-3 = T1-T3), ``light`` and ``gain``. Each (session, light)
    group is ``dry_sequences`` sequences before the hot water, then T1, T2, T3 (balanced).
    ``session_offset`` numbers the groups from there (a multiple of 3 keeps the light cycle)."""
    diff = resolve_difficulty(difficulty)
    rng, xrng = _rngs(seed)
    hard = diff.scene_nuisances
    sensor = get_sensor("nir-10")
    wl = np.array(sensor.wavelengths_nm, np.float32)
    h, w = size
    per = dry_sequences + 3
    n_seq, n_sess, seq = _layout(n_samples, diff.frames_per_sequence, per)
    time_of_seq = np.maximum(np.arange(n_seq) % per - dry_sequences + 1, 0)
    group = np.arange(n_seq) // per                     # (session, light) group of sequences
    light_of_seq = (group + session_offset) % len(LIGHTS)
    n = n_samples
    base = _grass_reflectance(wl)
    n_grp = int(group.max()) + 1
    vigour = np.exp(rng.normal(0, 0.12, (n_grp, 1))).astype(np.float32)
    spec = base[None] * vigour * np.exp(rng.normal(0, 0.03, (n_grp, wl.size))).astype(np.float32)
    tex = smooth_field(rng, n, h, w, beta=1.8)          # blades and clumps
    grass = spec[group[seq]][:, :, None, None] * np.exp(0.2 * tex[:, None])
    seq_rng = np.random.default_rng(rng.integers(2 ** 63))
    wl_weight = (0.6 + 0.4 * (wl - 713) / 207).astype(np.float32)   # water absorbs more at longer NIR
    drop = np.array([WATER_DROP[int(t)] for t in time_of_seq], np.float32)[seq]
    wet_ground, glint = None, None
    faint_s = np.zeros(n, bool)
    if not hard or diff.layout == "central":
        region = _patch(seq_rng, n_seq, h, w, 0.3, np.full(n_seq, 0.45, np.float32))[seq]
    else:
        # the watered region: anywhere, of any size and elongation, fixed per group (the same
        # patch of lawn is watered once and observed at T1-T3); faint in a share of the groups
        gsz = n_grp
        irregular = smooth_field(xrng, gsz, h, w, beta=2.5)[group[seq]]
        geo = [xrng.uniform(-0.7, 0.7, gsz), xrng.uniform(-0.7, 0.7, gsz), xrng.uniform(0.2, 0.6, gsz),
               np.exp(xrng.uniform(0, np.log(2.5), gsz)), xrng.uniform(0, np.pi, gsz)]
        cy, cx, rad, asp, ang = (np.asarray(v, np.float32)[group[seq]][:, None] for v in geo)
        region = _ellipses(h, w, cy, cx, rad, asp, ang, irregular)[:, 0]
        is_faint = xrng.random(gsz) < diff.sheen_fraction
        faint = np.where(is_faint, xrng.uniform(0.25, 0.6, gsz), 1.0)
        drop = drop * faint.astype(np.float32)[group[seq]]
        faint_s = is_faint[group[seq]] & (time_of_seq[seq] > 0)
    factor = 1.0 - (drop[:, None, None, None] * region[:, None]) * wl_weight[None, :, None, None]
    scene = (grass * factor).astype(np.float32)
    if hard:
        hp, wp = h, w
        gidx = group[seq]
        if diff.moisture > 0:        # dew and wet patches: the same NIR signature, weaker
            f = np.clip(_patches(xrng, n_grp, hp, wp, 0.05, 0.5, beta=3.0) + _transitions(xrng, n_grp, hp, wp), 0, 1)
            lvl = xrng.uniform(0.3, 1.0, n_seq).astype(np.float32)[seq]
            wet_ground = diff.moisture * lvl[:, None, None] * f[gidx]
            scene = scene * (1.0 - 0.12 * wet_ground[:, None] * wl_weight[None, :, None, None])
        if diff.minerals > 0:        # bare soil between the tufts
            amp = diff.minerals * xrng.uniform(0, 1, n_grp).astype(np.float32)
            f = (_patches(xrng, n_grp, hp, wp, 0.03, 0.35, beta=2.2) * amp[:, None, None])[gidx][:, None]
            scene = (1 - f) * scene + f * _bare_soil_nir(wl)[None, :, None, None]
        if diff.vegetation > 0:      # senescent / dry grass patches
            amp = diff.vegetation * xrng.uniform(0.2, 1, n_grp).astype(np.float32)
            f = (_patches(xrng, n_grp, hp, wp, 0.05, 0.45, beta=2.4) * amp[:, None, None])[gidx][:, None]
            dry = _dry_grass_reflectance(wl)[None, :, None, None] * np.exp(0.2 * tex[:, None])
            scene = (1 - f) * scene + f * dry
        wet = np.clip((wet_ground if wet_ground is not None else 0.0) + (drop > 0)[:, None, None] * region, 0, 1)
        glint = _glints(xrng, wet.astype(np.float32), diff.glints) if diff.glints > 0 else None
    shapes = np.stack([_light_shape(LIGHTS[i], wl) for i in light_of_seq])
    x, g = _acquire(rng, scene.astype(np.float32), seq, n_seq, diff, light_shape=shapes, exposure=0.5,
                    xrng=xrng if hard else None, wavelengths=wl, glint=glint)
    t = time_of_seq[seq]
    y = (t > 0).astype(np.int64)
    light = np.array([LIGHTS[i] for i in light_of_seq[seq]])
    sequences = np.array([f"group{gr + session_offset:03d}-{LIGHTS[li]}/seq{q % per}-T{tt}" for gr, li, q, tt in
                          zip(group[seq], light_of_seq[seq], seq, t)])
    extras = _target_extras(region * (t > 0)[:, None, None], faint_s)
    return x, y, sequences, {"time": t, "light": light, "gain": g, **extras}
