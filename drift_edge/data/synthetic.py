"""Synthetic scenes that follow the paper's acquisition model ``X = g * S + eta`` (Eq. 1).

``S`` is a band-wise reflectance scene, ``g`` a per-sample, per-band multiplicative factor
(illumination level and colour, sensor gain) times a smooth spatial shading field (shadows),
``eta`` additive sensor noise; the result is quantised to 16-bit DN and returned
reflectance-scaled (DN / 65535), exactly like a real capture after loading.

Two scenarios of the paper:

- ``oil-on-soil`` (sensor ``rededge-p``, classes ``soil``, ``oil``): textured soil; a session
  is three passes over clean soil then three oil-addition stages, each one *sequence* of
  consecutive frames (classes balanced). An oil patch near the centre grows in area and thickness stage by
  stage and darkens red, red edge and NIR much more than blue and green.
- ``water-on-grass`` (sensor ``nir-10``, classes ``dry``, ``wet``): grass with a NIR plateau
  and a reflectance peak near 897 nm under sunlight, LED or halogen light (different
  spectral shapes of ``g``); hot water lowers the NIR response in a region, increasingly at
  T1 < T2 < T3 (paper: "a decrease that becomes more evident over time"). Sequences: three
  dry "before" sequences and T1, T2, T3 of each (session, light source).

The physics is modelled as described; the generator was not tuned to reproduce Table I.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..bands import get_sensor
from ..errors import BadInput

DN_MAX = 65535.0


@dataclass(frozen=True)
class Difficulty:
    """Knobs of the acquisition model. Defaults aim at field conditions in which absolute
    intensity is an unreliable cue: overall level varies ~6x between sequences."""
    gain_range: tuple[float, float] = (0.4, 2.4)   # log-uniform per-sequence illumination/gain level
    band_gain_jitter: float = 0.15                 # lognormal sigma of per-band gain (light colour, sensor)
    frame_gain_jitter: float = 0.08                # lognormal sigma of per-frame change within a sequence
    shadow_strength: float = 0.5                   # max darkening of smooth shading / cast shadows
    noise: float = 0.004                           # additive noise sigma (reflectance units)
    shot_noise: float = 0.01                       # signal-dependent noise: sigma = shot_noise * sqrt(signal)
    frames_per_sequence: int = 8

    def to_dict(self) -> dict:
        return asdict(self)


SCENARIOS = {"rededge-p": "oil-on-soil", "nir-10": "water-on-grass"}
CLASS_NAMES = {"oil-on-soil": ["soil", "oil"], "water-on-grass": ["dry", "wet"]}


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-np.clip(z, -40.0, 40.0)))


def smooth_field(rng: np.random.Generator, n: int, h: int, w: int, beta: float = 3.0) -> np.ndarray:
    """Zero-mean, unit-std random fields [n, h, w] with a 1/f^beta power spectrum."""
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.sqrt(fx ** 2 + fy ** 2)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2.0)
    amp[0, 0] = 0.0
    spec = (rng.standard_normal((n, h, fx.shape[1])) + 1j * rng.standard_normal((n, h, fx.shape[1]))) * amp
    field = np.fft.irfft2(spec, s=(h, w), axes=(1, 2))
    field -= field.mean(axis=(1, 2), keepdims=True)
    field /= field.std(axis=(1, 2), keepdims=True) + 1e-12
    return field.astype(np.float32)


def _grid(h: int, w: int):
    yy, xx = np.meshgrid(np.linspace(-1, 1, h, dtype=np.float32), np.linspace(-1, 1, w, dtype=np.float32),
                         indexing="ij")
    return yy, xx


def _patch(rng, n, h, w, centre_jitter, radius, softness=0.15):
    """Soft irregular blobs [n, h, w] in [0, 1] of the given radius (fraction of half-width)."""
    yy, xx = _grid(h, w)
    cy = rng.uniform(-centre_jitter, centre_jitter, n).astype(np.float32)[:, None, None]
    cx = rng.uniform(-centre_jitter, centre_jitter, n).astype(np.float32)[:, None, None]
    r = np.sqrt((yy[None] - cy) ** 2 + (xx[None] - cx) ** 2)
    edge = radius[:, None, None] * (1.0 + 0.25 * smooth_field(rng, n, h, w, beta=2.5))
    return _sigmoid((edge - r) / softness * 8.0)


def _shading(rng, n, h, w, strength):
    """Multiplicative shading in [1 - strength, 1]: smooth illumination falloff plus, in half
    of the frames, a soft-edged cast shadow (half-plane at a random angle)."""
    if strength <= 0:
        return np.ones((n, h, w), np.float32)
    smooth = _sigmoid(smooth_field(rng, n, h, w, beta=4.0))          # (0, 1)
    yy, xx = _grid(h, w)
    ang = rng.uniform(0, 2 * np.pi, n).astype(np.float32)[:, None, None]
    off = rng.uniform(-0.8, 0.8, n).astype(np.float32)[:, None, None]
    d = np.cos(ang) * xx[None] + np.sin(ang) * yy[None] - off
    cast = _sigmoid(d * 12.0) * (rng.random(n) < 0.5)[:, None, None]
    dark = np.clip(0.4 * smooth + 0.6 * cast, 0.0, 1.0)
    return (1.0 - strength * dark).astype(np.float32)


def _acquire(rng, scene, seq_of_frame, n_seq, diff: Difficulty, light_shape=None, exposure=1.0):
    """Apply X = g * shading * S + eta and 16-bit quantisation to scene [N, B, H, W].
    ``exposure`` is the nominal exposure of the camera (bright NIR scenes are exposed shorter)."""
    n, b, h, w = scene.shape
    lo, hi = diff.gain_range
    level = exposure * np.exp(rng.uniform(np.log(lo), np.log(hi), n_seq))
    colour = np.exp(rng.normal(0.0, diff.band_gain_jitter, (n_seq, b)))
    g = level[:, None] * colour
    if light_shape is not None:
        g = g * light_shape
    g = g[seq_of_frame] * np.exp(rng.normal(0.0, diff.frame_gain_jitter, (n, 1)))
    shade = _shading(rng, n, h, w, diff.shadow_strength)[:, None]
    signal = g[:, :, None, None].astype(np.float32) * shade * scene
    sigma = diff.noise + diff.shot_noise * np.sqrt(np.clip(signal, 0, None))
    x = signal + sigma * rng.standard_normal(signal.shape, dtype=np.float32)
    dn = np.clip(np.rint(x * DN_MAX), 0, DN_MAX).astype(np.uint16)
    return dn.astype(np.float32) / np.float32(DN_MAX), g


def _layout(n_samples, frames, groups_per_session):
    n_seq = int(np.ceil(n_samples / frames))
    n_sess = int(np.ceil(n_seq / groups_per_session))
    seq = np.repeat(np.arange(n_seq), frames)[:n_samples]
    return n_seq, n_sess, seq


# --- oil on soil (RedEdge-P: blue, green, red, red_edge, nir, panchromatic) ----------------
SOIL_REFLECTANCE = np.array([0.09, 0.13, 0.19, 0.23, 0.28], np.float32)   # dry soil, B G R RE NIR
OIL_TRANSMISSION = np.array([0.80, 0.74, 0.48, 0.42, 0.36], np.float32)    # fully oiled / clean ratio
PAN_WEIGHTS = np.array([0.25, 0.35, 0.30, 0.10, 0.0], np.float32)          # pan ~ broadband visible


def oil_on_soil(n_samples: int, size=(32, 32), seed: int = 42, difficulty: Difficulty | None = None,
                oil_stages: int = 3, clean_sequences: int = 3):
    """Returns ``X [N, 6, H, W]`` float32 reflectance-scaled, ``y`` int64, ``sequences`` (str),
    and a dict with per-sample ``stage``, ``session`` and ``gain``.

    A session is ``clean_sequences`` passes over the clean soil (static and flying modes)
    followed by ``oil_stages`` successive oil additions; with the defaults the two classes
    are balanced."""
    diff = difficulty or Difficulty()
    rng = np.random.default_rng(seed)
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
    blob_seq = _patch(seq_rng, n_seq, h, w, 0.3, np.maximum(radius_seq, 1e-3))
    blob = blob_seq[seq] * thick_seq[seq][:, None, None]
    blob = np.clip(blob * (1.0 + 0.05 * rng.standard_normal((n, 1, 1))), 0, 1).astype(np.float32)
    blob[stage == 0] = 0.0
    s5 = soil * (1.0 - blob[:, None] * (1.0 - OIL_TRANSMISSION[None, :, None, None]))
    pan = np.tensordot(PAN_WEIGHTS, s5, axes=([0], [1]))[:, None]
    scene = np.concatenate([s5, pan], axis=1).astype(np.float32)
    x, g = _acquire(rng, scene, seq, n_seq, diff)
    y = (stage > 0).astype(np.int64)
    sequences = np.array([f"session{s:03d}/seq{q % per_sess}-stage{t}" for s, q, t in zip(sess, seq, stage)])
    return x, y, sequences, {"stage": stage, "session": sess, "gain": g}


# --- water on grass (10-band NIR camera, 713-920 nm) ---------------------------------------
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


WATER_DROP = {0: 0.0, 1: 0.10, 2: 0.18, 3: 0.28}   # relative NIR decrease at T1, T2, T3


def water_on_grass(n_samples: int, size=(32, 32), seed: int = 42, difficulty: Difficulty | None = None,
                   dry_sequences: int = 3):
    """Returns ``X [N, 10, H, W]``, ``y`` (0 dry, 1 wet), ``sequences``, and a dict with
    per-sample ``time`` (0 before, 1-3 = T1-T3), ``light`` and ``gain``. Each (session, light)
    group is ``dry_sequences`` sequences before the hot water, then T1, T2, T3 (balanced)."""
    diff = difficulty or Difficulty()
    rng = np.random.default_rng(seed)
    sensor = get_sensor("nir-10")
    wl = np.array(sensor.wavelengths_nm, np.float32)
    h, w = size
    per = dry_sequences + 3
    n_seq, n_sess, seq = _layout(n_samples, diff.frames_per_sequence, per)
    time_of_seq = np.maximum(np.arange(n_seq) % per - dry_sequences + 1, 0)
    group = np.arange(n_seq) // per                     # (session, light) group of sequences
    light_of_seq = group % len(LIGHTS)
    n = n_samples
    base = _grass_reflectance(wl)
    n_grp = int(group.max()) + 1
    vigour = np.exp(rng.normal(0, 0.12, (n_grp, 1))).astype(np.float32)
    spec = base[None] * vigour * np.exp(rng.normal(0, 0.03, (n_grp, wl.size))).astype(np.float32)
    tex = smooth_field(rng, n, h, w, beta=1.8)          # blades and clumps
    grass = spec[group[seq]][:, :, None, None] * np.exp(0.2 * tex[:, None])
    seq_rng = np.random.default_rng(rng.integers(2 ** 63))
    region = _patch(seq_rng, n_seq, h, w, 0.3, np.full(n_seq, 0.45, np.float32))[seq]
    drop = np.array([WATER_DROP[int(t)] for t in time_of_seq], np.float32)[seq]
    wl_weight = (0.6 + 0.4 * (wl - 713) / 207).astype(np.float32)   # water absorbs more at longer NIR
    factor = 1.0 - (drop[:, None, None, None] * region[:, None]) * wl_weight[None, :, None, None]
    scene = (grass * factor).astype(np.float32)
    shapes = np.stack([_light_shape(LIGHTS[i], wl) for i in light_of_seq])
    x, g = _acquire(rng, scene, seq, n_seq, diff, light_shape=shapes, exposure=0.5)
    t = time_of_seq[seq]
    y = (t > 0).astype(np.int64)
    light = np.array([LIGHTS[i] for i in light_of_seq[seq]])
    sequences = np.array([f"group{gr:03d}-{LIGHTS[li]}/seq{q % per}-T{tt}" for gr, li, q, tt in
                          zip(group[seq], light_of_seq[seq], seq, t)])
    return x, y, sequences, {"time": t, "light": light, "gain": g}


def generate(sensor: str, n_samples: int, size=(32, 32), seed: int = 42, difficulty: Difficulty | None = None):
    """The scenario matching ``sensor``: ``(X, y, sequences, class_names, extras)``."""
    if n_samples < 1:
        raise BadInput(f"n_samples must be >= 1, got {n_samples}")
    scenario = SCENARIOS.get(sensor)
    if scenario is None:
        raise BadInput(f"no synthetic scenario for sensor {sensor!r}; have {', '.join(SCENARIOS)}")
    fn = oil_on_soil if scenario == "oil-on-soil" else water_on_grass
    x, y, seqs, extras = fn(n_samples, tuple(size), seed, difficulty)
    extras["scenario"] = scenario
    return x, y, seqs, list(CLASS_NAMES[scenario]), extras
