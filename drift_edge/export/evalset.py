"""The samples an export measures on: the held-out side for parity and retention, training
samples for int8 calibration (never held-out ones), the eager reference logits and the parity
subset."""
from __future__ import annotations

import time

import numpy as np
import torch

from ..errors import BadInput
from ..parity import with_cases_subset
from .progress import say

#: held-out samples used for parity and accuracy (None: the whole held-out side, so retention can
#: resolve a fraction of a point: 2016 tiny, 2016 edge by default), and train samples for int8
#: calibration (never from the held-out side)
N_EVAL = {"tiny": None, "edge": None, "paper": 32}
#: random-init exports (latency work): parity needs far fewer samples than retention
N_EVAL_RANDOM = 64
N_CALIB = {"tiny": 64, "edge": 64, "paper": 32}
#: held-out samples the fp32 artifacts are validated on where the side is large (their parity with
#: eager is what is checked, to 1e-4; a full edge side of 2016 samples would cost about 200 s of
#: fp32 inference per DRIFT export on 2 cores): an evenly spread subset, recorded as
#: ``accuracy_n_samples``; None: the whole side
N_PARITY = {"edge": 256}
#: samples per batch of the eager reference and of chunked copies
EVAL_CHUNK = 64


def _spread(n_total: int, n: int) -> np.ndarray:
    if n_total <= n:
        return np.arange(n_total)
    return np.unique(np.linspace(0, n_total - 1, n).round().astype(int))


def load_eval_data(cfg, data: str, *, need_calib: bool, weights: str, train_info: dict | None = None):
    """Held-out (test split) samples for parity/accuracy, train samples for calibration and, on
    trained weights, the validation split for accuracy control.

    Returns ``(eval_x, eval_y, calib_x, calib_y, control, info)``: the calibration samples come from
    the training split, never the test split; ``control`` ``(x, y)`` is the checkpoint's validation
    split (its own sessions at edge, else the split training carved: samples the model was neither
    trained nor calibrated on, and not the held-out side that retention is reported on), OpenVINO's
    accuracy-control set; None for random-init weights. With random-init weights and no
    ``drift_edge.data`` module, uniform noise stands in (recorded as such in the manifest)."""
    preset = cfg.preset
    try:
        from ..data import load_split  # noqa: F401 - is drift_edge.data importable?
    except ImportError as e:
        if weights != "random-init" or need_calib:
            raise BadInput(f"held-out data needs drift_edge.data, which is unavailable ({e})") from None
        rng = np.random.default_rng(42)
        x = rng.uniform(0.0, 1.0, size=(16, cfg.n_bands, *cfg.input_size)).astype(np.float32)
        return x, None, None, None, None, {"data": "uniform-noise (drift_edge.data unavailable)", "split": None,
                                           "n_samples": int(len(x))}
    from ..data import checkpoint_split, load_split
    if weights == "random-init" and data == "synthetic" and not (train_info or {}).get("data_spec"):
        def side(split):   # small sides: only parity and calibration need them
            return load_split(data, cfg, split, n_samples=N_CALIB.get(preset, 32), n_test=N_EVAL_RANDOM)
    else:
        def side(split):   # the dataset the checkpoint was trained on
            return checkpoint_split(data, cfg, split, train_info)
    x, y, info = side("test")
    n_eval = N_EVAL.get(preset, 32)
    if n_eval is None or n_eval >= len(x):   # the whole side, as it is (no copy of a large held-out set)
        ex, ey = np.ascontiguousarray(x, np.float32), np.asarray(y).astype(np.int64)
    else:
        idx = _spread(len(x), n_eval)
        ex, ey = np.ascontiguousarray(x[idx], np.float32), np.asarray(y)[idx].astype(np.int64)
    cx = cy = control = None
    if need_calib:
        tx, ty, _ = side("train")
        pick = _spread(len(tx), N_CALIB.get(preset, 32))
        cx, cy = np.ascontiguousarray(tx[pick], np.float32), np.asarray(ty)[pick].astype(np.int64)
        if weights == "trained":
            qx, qy, _ = side("val")
            control = np.ascontiguousarray(qx, np.float32), np.asarray(qy).astype(np.int64)
    return ex, ey, cx, cy, control, {
        "data": str(data), "split": "test", "n_samples": int(len(ex)), "n_test_side": int(len(x)),
        "source": info.get("source"), "data_spec": info.get("spec"), "n_calib": None if cx is None else int(len(cx)),
        "calibration_split": "train", "n_accuracy_control": None if control is None else int(len(control[1])),
        "accuracy_control_split": None if control is None else "val"}


def with_cases(cases: np.ndarray, ex: np.ndarray) -> np.ndarray:
    """The validation inputs: edge cases first, then the held-out samples, in one array
    (file-backed when large, :func:`drift_edge.data.backing.allocate`), filled chunk by chunk."""
    from ..data.backing import allocate
    vx = allocate((len(cases) + len(ex),) + tuple(ex.shape[1:]))
    vx[:len(cases)] = cases
    for i in range(0, len(ex), EVAL_CHUNK):
        vx[len(cases) + i:len(cases) + i + EVAL_CHUNK] = ex[i:i + EVAL_CHUNK]
    return vx


def reference_logits(model, vx: np.ndarray, progress: bool, arch: str) -> np.ndarray:
    """Eager fp32 logits of ``vx``, batch by batch (a whole held-out side in one forward pass
    would need gigabytes of activations at the edge size)."""
    t0 = time.perf_counter()
    out = []
    with torch.no_grad():
        for i in range(0, len(vx), EVAL_CHUNK):
            out.append(model(torch.from_numpy(np.ascontiguousarray(vx[i:i + EVAL_CHUNK]))).numpy())
    if len(vx) > 4 * EVAL_CHUNK:
        say(progress, f"  {arch}: eager fp32 reference on {len(vx)} samples in {time.perf_counter() - t0:.0f} s")
    return np.concatenate(out)


def parity_set(preset: str, vx, ref, names, n_cases: int, ey):
    """What the fp32 artifacts are validated on: everything, or (``N_PARITY``) the edge cases and
    an evenly spread subset of the held-out side: ``(x, ref, names, ref_eval, ey, subset)``,
    ``subset`` the held-out indices (None: all). The int8 and bf16 variants are judged on the
    whole side."""
    n_eval = len(vx) - n_cases
    n = N_PARITY.get(preset)
    if n is None or n >= n_eval:
        return vx, ref, names, ref[n_cases:], ey, None
    pick = _spread(n_eval, n)
    px, pref, pnames, pey = with_cases_subset(vx, ref, names, n_cases, ey, pick)
    return px, pref, pnames, ref[n_cases:][pick], pey, pick
