"""The acquisition model ``X = g * S + eta`` (paper Eq. 1) shared by every scene: random streams,
smooth fields, shading, the nuisances that do not cancel in ratios, quantisation to 16-bit DN."""
from __future__ import annotations

import numpy as np

from ...errors import BadInput
from .difficulty import Difficulty

DN_MAX = 65535.0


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
