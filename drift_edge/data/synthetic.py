"""Synthetic scenes that follow the paper's acquisition model ``X = g * S + eta`` (Eq. 1).

``S`` is a band-wise reflectance scene, ``g`` a per-sample, per-band multiplicative factor
(illumination level and colour, sensor gain) times a smooth spatial shading field (shadows),
``eta`` additive sensor noise; the result is quantised to 16-bit DN and returned
reflectance-scaled (DN / 65535), exactly like a real capture after loading.

Two scenarios of the paper:

- ``oil-on-soil`` (sensor ``rededge-p``, classes ``soil``, ``oil``): textured soil; a session
  is three passes over clean soil then three oil-addition stages, each one *sequence* of
  consecutive frames (classes balanced). Oil grows in area and thickness stage by stage and
  darkens red, red edge and NIR much more than blue and green.
- ``water-on-grass`` (sensor ``nir-10``, classes ``dry``, ``wet``): grass with a NIR plateau
  and a reflectance peak near 897 nm under sunlight, LED or halogen light (different
  spectral shapes of ``g``); hot water lowers the NIR response in a region, increasingly at
  T1 < T2 < T3 (paper: "a decrease that becomes more evident over time"). Sequences: three
  dry "before" sequences and T1, T2, T3 of each (session, light source).

Two difficulties (:data:`DIFFICULTIES`, selectable by name):

- ``easy``: the original scenes. Every nuisance (sequence level, frame gain, shading, cast
  shadows, most texture) is common to all bands and cancels in any ratio; the only colour
  nuisance is a per-sequence band gain constant over the image; the target is near the
  centre. One centre-minus-border log ratio and one threshold classify oil-on-soil.
- ``hard`` (the default): adds nuisances that do *not* cancel in ratios, each a physical
  effect of field acquisition: wet-soil patches and dry/wet transitions (water absorbs more
  at longer wavelengths), iron-oxide and organic-matter patches (change blue/red and
  NIR/red), vegetation and litter cover (raise red edge and NIR), bluish skylight in cast
  shadows, per-band vignetting (one lens per band), sub-pixel band-to-band misregistration
  and specular glints that saturate the bands with the highest gain; the target varies in
  position, size, shape and thickness, including thin sheens of weak spectral contrast.

``easy`` reproduces the original generator bit for bit: the added nuisances draw from a
separate random stream, so the original stream is consumed exactly as before.

The physics is modelled as described; the generator was not tuned to reproduce Table I.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from dataclasses import field as dataclass_field

import numpy as np

from ..bands import get_sensor
from ..errors import BadInput
from .backing import allocate

DN_MAX = 65535.0
GENERATOR_VERSION = 2          # recorded in dataset specs; bump when the scenes change


@dataclass(frozen=True)
class Difficulty:
    """Knobs of the acquisition model and the scene. The defaults are the ``hard`` scenes;
    :data:`EASY` switches the scene-level nuisances off. Every knob at 0 is "off"."""
    # --- acquisition, common to all bands (cancel in ratios), as in the original generator
    gain_range: tuple[float, float] = (0.4, 2.4)   # log-uniform per-sequence illumination/gain level
    band_gain_jitter: float = 0.15                 # lognormal sigma of per-band gain (light colour, sensor)
    frame_gain_jitter: float = 0.08                # lognormal sigma of per-frame change within a sequence
    shadow_strength: float = 0.5                   # max darkening of smooth shading / cast shadows
    noise: float = 0.004                           # additive noise sigma (reflectance units)
    shot_noise: float = 0.01                       # signal-dependent noise: sigma = shot_noise * sqrt(signal)
    frames_per_sequence: int = 4                   # hard: more, shorter sequences (easy: 8)
    # --- spatially varying colour nuisances (do not cancel in ratios)
    moisture: float = 0.5          # max wetness (0..1) of wet patches / dry-wet transitions
    minerals: float = 0.4          # strength (log reflectance) of iron-oxide and organic-matter patches
    vegetation: float = 0.3       # max fractional cover of vegetation / litter patches
    shadow_tint: float = 0.25      # skylight colour in shadows: log darkening of the longest band relative to the shortest
    vignetting: float = 0.25       # max per-band radial falloff at the image corners
    misregistration_px: float = 1.0  # max band-to-band shift in pixels (sub-pixel, per sequence + per frame)
    glints: float = 1.5            # expected specular glints per image on fully wet (or oiled) ground
    # --- the target (oil patch, hot-water region)
    layout: str = "random"         # "central" (near the centre, fixed size schedule) | "random"
    sheen_fraction: float = 0.15   # share of sessions whose target is a thin sheen / faint wet region

    def __post_init__(self):
        if self.layout not in ("central", "random"):
            raise BadInput(f"difficulty layout must be 'central' or 'random', got {self.layout!r}")
        lo, hi = self.gain_range
        if not 0 < lo <= hi:
            raise BadInput(f"gain_range must satisfy 0 < lo <= hi, got {self.gain_range}")
        if self.frames_per_sequence < 1:
            raise BadInput(f"frames_per_sequence must be >= 1, got {self.frames_per_sequence}")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and v < 0:
                raise BadInput(f"difficulty knob {f.name} must be >= 0, got {v}")
        if self.moisture > 1 or self.vegetation > 1 or self.vignetting >= 1 or self.sheen_fraction > 1:
            raise BadInput("moisture, vegetation and sheen_fraction must be <= 1 and vignetting < 1")

    @property
    def scene_nuisances(self) -> bool:
        """Whether any of the ratio-changing nuisances or the random layout is on."""
        return bool(self.moisture or self.minerals or self.vegetation or self.shadow_tint or self.vignetting
                    or self.misregistration_px or self.glints or self.layout != "central")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gain_range"] = list(self.gain_range)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Difficulty":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise BadInput(f"unknown difficulty knobs {sorted(unknown)}; known: {sorted(known)}")
        d = dict(d)
        if "gain_range" in d:
            d["gain_range"] = tuple(float(v) for v in d["gain_range"])
        return cls(**d)


HARD = Difficulty()
EASY = Difficulty(frames_per_sequence=8, moisture=0.0, minerals=0.0, vegetation=0.0, shadow_tint=0.0, vignetting=0.0,
                  misregistration_px=0.0, glints=0.0, layout="central", sheen_fraction=0.0)
DIFFICULTIES = {"easy": EASY, "hard": HARD}
DEFAULT_DIFFICULTY = "hard"


def resolve_difficulty(spec=None) -> Difficulty:
    """A :class:`Difficulty` from ``None`` (the default, ``hard``), a name in
    :data:`DIFFICULTIES`, a dict of knobs (as recorded by :func:`difficulty_record`) or a
    :class:`Difficulty`."""
    if spec is None:
        return DIFFICULTIES[DEFAULT_DIFFICULTY]
    if isinstance(spec, Difficulty):
        return spec
    if isinstance(spec, str):
        try:
            return DIFFICULTIES[spec]
        except KeyError:
            raise BadInput(f"unknown difficulty {spec!r}; valid: {', '.join(DIFFICULTIES)}") from None
    if isinstance(spec, dict):
        return Difficulty.from_dict(spec)
    raise BadInput(f"difficulty must be a name, a dict or a Difficulty, got {type(spec).__name__}")


def difficulty_record(diff: Difficulty):
    """What a dataset's info records: the preset name where the knobs equal one, else the knobs."""
    for name, d in DIFFICULTIES.items():
        if d == diff:
            return name
    return diff.to_dict()


SCENARIOS = {"rededge-p": "oil-on-soil", "nir-10": "water-on-grass"}
CLASS_NAMES = {"oil-on-soil": ["soil", "oil"], "water-on-grass": ["dry", "wet"]}


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-np.clip(z, -40.0, 40.0)))


def _rngs(seed):
    """The original stream and the stream of the added (hard) nuisances. ``seed`` is an int or
    a tuple of ints (chunks of :func:`generate_split`)."""
    key = [int(s) for s in (seed if isinstance(seed, (tuple, list)) else (seed,))]
    if any(k < 0 for k in key):
        raise BadInput(f"seed must be >= 0, got {seed}")
    main = np.random.default_rng(key[0] if len(key) == 1 else key)
    return main, np.random.default_rng(key + [0x15E])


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


# --- the added (hard) nuisances: all vectorised, all drawn from the second stream -------------
def _static(field_sess, sess, iy, ix):
    """A session-static field [S, H+pad, W+pad] as seen by each frame (the camera moves a few
    pixels between frames, the ground does not)."""
    return field_sess[sess[:, None, None], iy, ix]


def _patches(xrng, n_sess, hp, wp, cover_lo, cover_hi, beta=2.6, sharpness=4.0):
    """Soft patches [S, hp, wp] in [0, 1] covering roughly ``cover`` of the ground, the cover
    drawn per session uniformly in [cover_lo, cover_hi] (threshold on a 1/f field)."""
    field = smooth_field(xrng, n_sess, hp, wp, beta=beta)
    cover = xrng.uniform(cover_lo, cover_hi, n_sess)
    srt = np.sort(field.reshape(n_sess, -1), axis=1)
    idx = np.clip(np.rint((1.0 - cover) * (srt.shape[1] - 1)), 0, srt.shape[1] - 1).astype(np.intp)
    thr = srt[np.arange(n_sess), idx]
    return _sigmoid((field - thr.astype(np.float32)[:, None, None]) * sharpness).astype(np.float32)


def _transitions(xrng, n_sess, hp, wp, p=0.5):
    """Dry/wet transitions [S, hp, wp]: in a share ``p`` of the sessions a soft, wavy boundary
    at a random angle and offset, wet on one side (an irrigation edge, a drying front)."""
    yy, xx = _grid(hp, wp)
    ang = xrng.uniform(0, 2 * np.pi, n_sess).astype(np.float32)[:, None, None]
    off = xrng.uniform(-0.7, 0.7, n_sess).astype(np.float32)[:, None, None]
    wav = 0.15 * smooth_field(xrng, n_sess, hp, wp, beta=3.5)
    d = np.cos(ang) * xx[None] + np.sin(ang) * yy[None] - off + wav
    return (_sigmoid(d * 5.0) * (xrng.random(n_sess) < p)[:, None, None]).astype(np.float32)


def _ellipses(h, w, cy, cx, radius, aspect, angle, irregular, softness=0.12):
    """Soft irregular ellipses [N, K, h, w] of equal area pi * radius^2 (fraction of the half-width);
    ``cy, cx, radius, aspect, angle`` are [N, K], ``irregular`` [N, h, w] (boundary wobble)."""
    yy, xx = _grid(h, w)
    dy = yy[None, None] - cy[..., None, None]
    dx = xx[None, None] - cx[..., None, None]
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    u, v = c * dx + s * dy, -s * dx + c * dy
    sa = np.sqrt(aspect)[..., None, None]
    r = np.sqrt((u / sa) ** 2 + (v * sa) ** 2) / np.maximum(radius[..., None, None], 1e-3)
    edge = 1.0 + 0.3 * irregular[:, None]
    return _sigmoid((edge - r) / softness).astype(np.float32) * (radius[..., None, None] > 0)


def _vignetting(xrng, n_seq, b, h, w, strength):
    """Per-sequence, per-band radial falloff [S, B, h, w]: one lens and filter per band, a
    slightly different optical centre and falloff each (aperture, focus)."""
    yy, xx = _grid(h, w)
    cy = xrng.uniform(-0.15, 0.15, (n_seq, b, 1, 1)).astype(np.float32)
    cx = xrng.uniform(-0.15, 0.15, (n_seq, b, 1, 1)).astype(np.float32)
    k = xrng.uniform(0.0, strength, (n_seq, b, 1, 1)).astype(np.float32)
    r2 = ((yy[None, None] - cy) ** 2 + (xx[None, None] - cx) ** 2) / 2.0
    return np.clip(1.0 - k * r2, 0.05, 1.0).astype(np.float32)


def _shift_bands(img, dy, dx):
    """Shift every (sample, band) image [N, B, H, W] by (dy, dx) [N, B] pixels with separable
    bilinear interpolation (edge pixels repeated): ``out[i, j] = img[i + dy, j + dx]``."""
    n, b, h, w = img.shape

    def along(a, shift, axis, size):
        pos = np.arange(size, dtype=np.float32)[None, None] + shift[:, :, None].astype(np.float32)
        p0 = np.floor(pos)
        f = (pos - p0).astype(np.float32)
        i0 = np.clip(p0, 0, size - 1).astype(np.intp)
        i1 = np.clip(p0 + 1, 0, size - 1).astype(np.intp)
        if axis == 2:
            shape = (n, b, size, 1)
            i0, i1, f = (np.broadcast_to(v.reshape(shape), a.shape) for v in (i0, i1, f))
        else:
            shape = (n, b, 1, size)
            i0, i1, f = (np.broadcast_to(v.reshape(shape), a.shape) for v in (i0, i1, f))
        return (1 - f) * np.take_along_axis(a, i0, axis) + f * np.take_along_axis(a, i1, axis)

    return along(along(img, dy, 2, h), dx, 3, w).astype(np.float32)


def _misregistration(xrng, n, b, seq, n_seq, max_px):
    """Per-band shifts (dy, dx) [N, B]: a per-sequence registration residual of up to
    ``max_px`` pixels (random direction) plus a small per-frame jitter (vibration, timing)."""
    mag = xrng.uniform(0.1, 1.0, (n_seq, b)) * max_px
    ang = xrng.uniform(0, 2 * np.pi, (n_seq, b))
    jit = xrng.normal(0.0, 0.12 * max_px, (2, n, b))
    dy = mag[seq] * np.sin(ang[seq]) + jit[0]
    dx = mag[seq] * np.cos(ang[seq]) + jit[1]
    return dy.astype(np.float32), dx.astype(np.float32)


def _glints(xrng, wet, rate):
    """Specular glints [N, H, W] (reflectance units, spectrally flat: a mirror reflection of the
    source): Poisson spots with density proportional to the wet / oily share of the ground,
    ``rate`` per image on fully wet ground, amplitude log-uniform in [0.3, 4]."""
    n, h, w = wet.shape
    p = np.clip(rate * wet / (h * w), 0.0, 1.0)
    amp = np.exp(xrng.uniform(np.log(0.3), np.log(4.0), (n, h, w))).astype(np.float32)
    spots = (xrng.random((n, h, w), dtype=np.float32) < p) * amp
    k = np.exp(-0.5 * (np.arange(-2, 3) / 0.7) ** 2).astype(np.float32)
    pad = np.pad(spots, ((0, 0), (2, 2), (2, 2)))
    rows = sum(k[i] * pad[:, i:i + h, :] for i in range(5))
    return sum(k[j] * rows[:, :, j:j + w] for j in range(5)).astype(np.float32)


def _acquire(rng, scene, seq_of_frame, n_seq, diff: Difficulty, light_shape=None, exposure=1.0,
             xrng=None, wavelengths=None, glint=None):
    """Apply X = g * shading * S + eta and 16-bit quantisation to scene [N, B, H, W].
    ``exposure`` is the nominal exposure of the camera (bright NIR scenes are exposed shorter).

    With ``xrng`` (hard scenes) also: bluish skylight in shadows (``shadow_tint``, needs
    ``wavelengths``), specular ``glint`` [N, H, W] added to the scene, per-band vignetting and
    band-to-band misregistration, all before the noise and the quantisation; saturated pixels
    clip at the 16-bit maximum."""
    n, b, h, w = scene.shape
    lo, hi = diff.gain_range
    level = exposure * np.exp(rng.uniform(np.log(lo), np.log(hi), n_seq))
    colour = np.exp(rng.normal(0.0, diff.band_gain_jitter, (n_seq, b)))
    g = level[:, None] * colour
    if light_shape is not None:
        g = g * light_shape
    g = g[seq_of_frame] * np.exp(rng.normal(0.0, diff.frame_gain_jitter, (n, 1)))
    shade = _shading(rng, n, h, w, diff.shadow_strength)[:, None]
    if xrng is not None:
        if glint is not None:
            scene = scene + glint[:, None]
        if diff.shadow_tint > 0 and diff.shadow_strength > 0:
            wl = np.asarray(wavelengths, np.float32)
            tau = (wl - wl.min()) / max(float(wl.max() - wl.min()), 1e-6)
            dark = (1.0 - shade) / diff.shadow_strength                  # [N, 1, H, W] in [0, 1]
            shade = shade * np.exp(-diff.shadow_tint * dark * tau[None, :, None, None])
        if diff.vignetting > 0:
            shade = shade * _vignetting(xrng, n_seq, b, h, w, diff.vignetting)[seq_of_frame]
    signal = g[:, :, None, None].astype(np.float32) * shade * scene
    if xrng is not None and diff.misregistration_px > 0:
        signal = _shift_bands(signal, *_misregistration(xrng, n, b, seq_of_frame, n_seq, diff.misregistration_px))
    sigma = diff.noise + diff.shot_noise * np.sqrt(np.clip(signal, 0, None))
    x = signal + sigma * rng.standard_normal(signal.shape, dtype=np.float32)
    dn = np.clip(np.rint(x * DN_MAX), 0, DN_MAX).astype(np.uint16)
    return dn.astype(np.float32) / np.float32(DN_MAX), g


def _target_extras(mask, sheen) -> dict:
    """Per-sample description of the target (oil patch, watered region) for analysis:
    ``cover`` (share of the frame where the soft mask exceeds 1/2), ``centre`` [N, 2] (mask-
    weighted centroid in [-1, 1] coordinates, y then x; NaN without a target), ``sheen``."""
    _, h, w = mask.shape
    yy, xx = _grid(h, w)
    tot = mask.sum((1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        cy = np.where(tot > 1e-6, (mask * yy).sum((1, 2)) / tot, np.nan)
        cx = np.where(tot > 1e-6, (mask * xx).sum((1, 2)) / tot, np.nan)
    return {"cover": (mask > 0.5).mean((1, 2)), "centre": np.stack([cy, cx], 1).astype(np.float32),
            "sheen": np.asarray(sheen, bool)}


def _layout(n_samples, frames, groups_per_session):
    n_seq = int(np.ceil(n_samples / frames))
    n_sess = int(np.ceil(n_seq / groups_per_session))
    seq = np.repeat(np.arange(n_seq), frames)[:n_samples]
    return n_seq, n_sess, seq


# --- oil on soil (RedEdge-P: blue, green, red, red_edge, nir, panchromatic) ----------------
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


def _scenario(sensor: str):
    scenario = SCENARIOS.get(sensor)
    if scenario is None:
        raise BadInput(f"no synthetic scenario for sensor {sensor!r}; have {', '.join(SCENARIOS)}")
    return scenario, (oil_on_soil if scenario == "oil-on-soil" else water_on_grass)


def generate(sensor: str, n_samples: int, size=(32, 32), seed: int = 42, difficulty: Difficulty | str | None = None):
    """The scenario matching ``sensor``: ``(X, y, sequences, class_names, extras)``.
    ``difficulty``: a name (``"hard"``, the default, or ``"easy"``), a dict of knobs or a
    :class:`Difficulty`; ``extras["difficulty"]`` records it (:func:`difficulty_record`)."""
    if n_samples < 1:
        raise BadInput(f"n_samples must be >= 1, got {n_samples}")
    scenario, fn = _scenario(sensor)
    diff = resolve_difficulty(difficulty)
    x, y, seqs, extras = fn(n_samples, tuple(size), seed, diff)
    extras["scenario"] = scenario
    extras["difficulty"] = difficulty_record(diff)
    return x, y, seqs, list(CLASS_NAMES[scenario]), extras


# --- separate train and test sides -----------------------------------------------------------
SESSIONS_PER_CHUNK = 6          # whole sessions (oil-on-soil) / (session, light) groups per chunk
SIDES = {"train": 0, "test": 1, "val": 2}


def chunk_size(difficulty=None) -> int:
    """Samples per independently seeded chunk of :func:`generate_side`: whole sessions of six
    sequences (both scenarios), ``SESSIONS_PER_CHUNK`` of them."""
    return SESSIONS_PER_CHUNK * 6 * resolve_difficulty(difficulty).frames_per_sequence


@dataclass
class SyntheticSplit:
    """Train, validation and test sides generated apart (:func:`generate_split`). ``x, y,
    sequences`` hold the sides in that order; ``train_idx``/``val_idx``/``test_idx`` index them
    (``val_idx`` empty when the spec has no validation side: validation is then carved from the
    training side); ``spec`` regenerates the same data (:func:`regenerate`)."""
    x: np.ndarray
    y: np.ndarray
    sequences: np.ndarray
    class_names: list
    train_idx: np.ndarray
    test_idx: np.ndarray
    extras: dict
    spec: dict
    val_idx: np.ndarray = dataclass_field(default_factory=lambda: np.arange(0))

    @property
    def source(self) -> str:
        s = self.spec
        d = s["difficulty"] if isinstance(s["difficulty"], str) else "custom"
        val = f"val={s['n_val']}," if s.get("n_val") else ""
        return (f"synthetic:{self.extras['scenario']}(train={s['n_train']},{val}test={s['n_test']},seed={s['seed']},"
                f"difficulty={d},v{s['generator_version']})")


def generate_side(sensor: str, side: str, n_samples: int, size=(32, 32), seed: int = 42,
                  difficulty: Difficulty | str | None = None, out: np.ndarray | None = None):
    """One side (``"train"``, ``"val"`` or ``"test"``) of :func:`generate_split` alone, e.g. the held-out
    set without its training side: ``(X, y, sequences, class_names, extras)``.

    A side is a concatenation of chunks of whole sessions (:func:`chunk_size` samples), chunk
    ``c`` generated with the seed ``(seed, side, c)`` and its sessions numbered from
    ``c * SESSIONS_PER_CHUNK``; chunks are generated whole and the last one cut, so a side of
    ``n`` samples is a prefix of a larger one. Sequence ids are prefixed with the side.

    Each chunk is written into ``X`` as it is made (``out``: an ``[n, B, H, W]`` float32 array to
    fill, e.g. a slice of a larger one; default :func:`allocate`), so memory holds one chunk
    besides ``X``."""
    if side not in SIDES:
        raise BadInput(f"side must be one of {', '.join(SIDES)}, got {side!r}")
    if n_samples < 1:
        raise BadInput(f"n_samples must be >= 1, got {n_samples}")
    scenario, fn = _scenario(sensor)
    diff = resolve_difficulty(difficulty)
    size = tuple(int(v) for v in size)
    cs = chunk_size(diff)
    n = n_samples
    x, ys, qs, exs = out, [], [], []
    for c in range(int(np.ceil(n / cs))):
        cx, cy, cq, cex = fn(cs, size, (seed, SIDES[side], c), diff, session_offset=c * SESSIONS_PER_CHUNK)
        take = min(cs, n - c * cs)
        if x is None:
            x = allocate((n,) + cx.shape[1:], cx.dtype)
        if x.shape != (n,) + cx.shape[1:]:
            raise BadInput(f"generate_side: out has shape {list(x.shape)}, the side is {[n, *cx.shape[1:]]}")
        x[c * cs:c * cs + take] = cx[:take]
        ys.append(cy[:take])
        qs.append(cq[:take])
        exs.append({k: v[:take] for k, v in cex.items()})
        del cx
    y = np.concatenate(ys)
    q = np.array([f"{side}/{s}" for s in np.concatenate(qs)])
    ex = {k: np.concatenate([e[k] for e in exs]) for k in exs[0]}
    ex["side"] = np.full(n, side)
    ex["scenario"] = scenario
    ex["difficulty"] = difficulty_record(diff)
    return x, y, q, list(CLASS_NAMES[scenario]), ex


def generate_split(sensor: str, n_train: int, n_test: int, size=(32, 32), seed: int = 42,
                   difficulty: Difficulty | str | None = None, train_only: bool = False,
                   n_val: int = 0) -> SyntheticSplit:
    """Train, validation and test sides of chosen sizes, generated from disjoint sessions (so no
    sequence, and not even a session, straddles the sides) with independent random streams: no
    side depends on another's size, and a larger side extends a smaller one
    (:func:`generate_side`). ``n_val`` 0 (the default): no validation side; carve one from the
    train side by sequence as usual (``stratified_group_split``). Sizes are used as given:
    multiples of ``6 * frames_per_sequence`` (24 hard, 48 easy) keep the classes exactly balanced.

    The sides are written chunk by chunk into one array (:func:`allocate`), train, then
    validation, then test, so each side is a contiguous range (:func:`side_view`).
    ``train_only``: the training and validation sides alone (what training needs); ``test_idx``
    is empty and the spec still names ``n_test`` (no other side depends on it)."""
    if n_train < 1 or n_test < 1:
        raise BadInput(f"n_train and n_test must be >= 1, got {n_train}, {n_test}")
    if isinstance(n_val, bool) or not isinstance(n_val, (int, np.integer)) or n_val < 0:
        raise BadInput(f"n_val must be an integer >= 0, got {n_val!r}")
    diff = resolve_difficulty(difficulty)
    size = tuple(int(v) for v in size)
    bands = len(get_sensor(sensor).band_names)
    n_made = 0 if train_only else n_test
    x = allocate((n_train + n_val + n_made, bands) + size)
    parts = [generate_side(sensor, "train", n_train, size, seed, diff, out=x[:n_train])[1:]]
    if n_val:
        parts.append(generate_side(sensor, "val", n_val, size, seed, diff, out=x[n_train:n_train + n_val])[1:])
    if not train_only:
        parts.append(generate_side(sensor, "test", n_test, size, seed, diff, out=x[n_train + n_val:])[1:])
    names = parts[0][2]
    first = parts[0][3]
    extras = {k: (np.concatenate([p[3][k] for p in parts]) if isinstance(v, np.ndarray) else v)
              for k, v in first.items()}
    spec = {"kind": "synthetic-split", "generator_version": GENERATOR_VERSION, "sensor": sensor,
            "n_train": int(n_train), "n_test": int(n_test), "size": list(size), "seed": int(seed),
            "difficulty": difficulty_record(diff)}
    if n_val:
        spec["n_val"] = int(n_val)      # absent, not 0: specs written before the validation side still match
    start = n_train + n_val
    return SyntheticSplit(x=x, y=np.concatenate([p[0] for p in parts]),
                          sequences=np.concatenate([p[1] for p in parts]), class_names=names,
                          train_idx=np.arange(n_train), val_idx=np.arange(n_train, start),
                          test_idx=np.arange(start, start + n_made), extras=extras, spec=spec)


def side_view(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``x[idx]``, as a view (no copy) when ``idx`` is a contiguous increasing range, as the
    sides of a :class:`SyntheticSplit` are."""
    idx = np.asarray(idx)
    if idx.ndim == 1 and idx.size and np.all(np.diff(idx) == 1):
        return x[int(idx[0]):int(idx[-1]) + 1]
    return x[idx]


def regenerate(spec: dict, train_only: bool = False) -> SyntheticSplit:
    """The exact data of a :class:`SyntheticSplit` from its ``spec`` (as stored in a
    checkpoint's train_info)."""
    if spec.get("kind") != "synthetic-split":
        raise BadInput(f"not a synthetic split spec: {spec!r}")
    if spec.get("generator_version") != GENERATOR_VERSION:
        raise BadInput(f"spec was written by synthetic generator v{spec.get('generator_version')}, "
                       f"this is v{GENERATOR_VERSION}: the scenes differ")
    return generate_split(spec["sensor"], spec["n_train"], spec["n_test"], tuple(spec["size"]), spec["seed"],
                          spec["difficulty"], train_only=train_only, n_val=spec.get("n_val", 0))


# --- single-ratio rule baselines -------------------------------------------------------------
def ratio_statistics(x: np.ndarray, eps: float = 1e-4, centre: float = 0.5, chunk: int = 64) -> dict:
    """Per sample and ordered band pair ``(p, q)``: the image mean of ``log((X_p + eps) /
    (X_q + eps))`` and its centre-minus-border contrast (mean over the central square of side
    ``centre * size`` minus the mean over the rest). Returns ``{"pairs", "mean", "contrast"}``,
    the statistics [N, K]."""
    n, b, h, w = x.shape
    pairs = [(p, q) for p in range(b) for q in range(b) if p != q]
    ch, cw = max(int(round(h * centre / 2)), 1), max(int(round(w * centre / 2)), 1)
    inner = np.zeros((h, w), bool)
    inner[h // 2 - ch:h // 2 + ch, w // 2 - cw:w // 2 + cw] = True
    pi, qi = np.array([p for p, _ in pairs]), np.array([q for _, q in pairs])
    mean = np.empty((n, len(pairs)), np.float64)
    contrast = np.empty_like(mean)
    for i in range(0, n, chunk):
        lx = np.log(x[i:i + chunk] + np.float32(eps))
        lr = lx[:, pi] - lx[:, qi]                                          # [n, K, H, W]
        mean[i:i + chunk] = lr.mean((2, 3), dtype=np.float64)
        contrast[i:i + chunk] = lr[:, :, inner].mean(2, dtype=np.float64) - lr[:, :, ~inner].mean(2, dtype=np.float64)
    return {"pairs": pairs, "mean": mean, "contrast": contrast}


def best_threshold(s: np.ndarray, y: np.ndarray) -> tuple[float, int, float]:
    """The threshold rule ``predict 1 iff sign * (s - t) > 0`` of best accuracy on ``(s, y)``
    (binary ``y``): ``(t, sign, accuracy)``; ``t`` at a midpoint between distinct values."""
    s, y = np.asarray(s, np.float64), np.asarray(y, np.int64)
    o = np.argsort(s, kind="stable")
    s, y = s[o], y[o]
    n, n1 = len(y), int(y.sum())
    ones_le = np.concatenate([[0], np.cumsum(y)])           # class-1 count among the k smallest
    k = np.arange(n + 1)
    acc_up = ((k - ones_le) + (n1 - ones_le)) / n           # predict 1 above the cut
    acc = np.stack([acc_up, 1.0 - acc_up])
    valid = np.ones(n + 1, bool)
    valid[1:n] = s[1:] > s[:-1]                             # cut only between distinct values
    acc[:, ~valid] = -1.0
    sign_i, cut = np.unravel_index(int(np.argmax(acc)), acc.shape)
    lo = s[cut - 1] if cut > 0 else s[0] - 1.0
    hi = s[cut] if cut < n else s[-1] + 1.0
    return float((lo + hi) / 2), (1 if sign_i == 0 else -1), float(acc[sign_i, cut])


def rule_accuracy(s, y, t, sign) -> float:
    s, y = np.asarray(s, np.float64), np.asarray(y)
    return float(((sign * (s - t) > 0).astype(np.int64) == y).mean())


def ratio_rule_baseline(x_train, y_train, x_test, y_test, eps: float = 1e-4, centre: float = 0.5) -> list[dict]:
    """Every single-ratio threshold rule: for each ordered pair and statistic (``mean``,
    ``contrast``, :func:`ratio_statistics`), the threshold chosen on the train side and its
    test accuracy, and the oracle (best threshold on the test side itself). Best first."""
    st_tr, st_te = ratio_statistics(x_train, eps, centre), ratio_statistics(x_test, eps, centre)
    rows = []
    for stat in ("mean", "contrast"):
        for k, (p, q) in enumerate(st_tr["pairs"]):
            t, sign, acc_tr = best_threshold(st_tr[stat][:, k], y_train)
            rows.append({"pair": (p, q), "statistic": stat, "threshold": t, "sign": sign, "train_accuracy": acc_tr,
                         "test_accuracy": rule_accuracy(st_te[stat][:, k], y_test, t, sign),
                         "oracle_test_accuracy": best_threshold(st_te[stat][:, k], y_test)[2]})
    return sorted(rows, key=lambda r: -r["test_accuracy"])
