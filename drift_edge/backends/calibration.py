"""What every runtime's int8 build shares, numpy only (no runtime is imported): the calibration
methods a build may name, the calibration samples (real training samples, fed to ONNX Runtime's
calibrators, torch.ao and PT2E observers and NNCF alike), labelled held-out samples, batching,
and the front end every int8 build keeps in float."""
from __future__ import annotations

import numpy as np

from ..errors import BadInput

#: the ratio and normalisation front end, kept in float by every int8 build: it costs no MACs
#: and 8-bit reflectance in front of a division is lossy (dark pixels, denominators near eps)
FLOAT_FRONTEND = ("norm_raw", "ratios", "norm_ratio")



def select_calibration(calib_x: np.ndarray, n_calib: int | None = None) -> np.ndarray:
    """The first ``n_calib`` samples (all when None) as contiguous float32 ``[N, B, H, W]``."""
    x = np.ascontiguousarray(np.asarray(calib_x, dtype=np.float32))
    if x.ndim != 4 or len(x) == 0:
        raise BadInput(f"calibration data must be a non-empty [N, B, H, W] array, got shape {list(x.shape)}")
    if n_calib is not None:
        if int(n_calib) < 1:
            raise BadInput(f"n_calib must be >= 1, got {n_calib}")
        x = x[: int(n_calib)]
    return x


def labelled_samples(x, y, what: str = "eval") -> tuple[np.ndarray, np.ndarray]:
    """``x`` as contiguous float32 ``[N, B, H, W]`` and ``y`` as N int64 labels; BadInput naming
    ``what`` (eval, validation) when they are empty, of another rank or of different lengths."""
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float32))
    y = np.asarray(y, dtype=np.int64)
    if x.ndim != 4 or len(x) == 0 or len(x) != len(y):
        raise BadInput(f"{what} data must be non-empty [N, B, H, W] with N labels, got {list(x.shape)} "
                       f"and {len(y)} labels")
    return x, y


def batches(x: np.ndarray, batch_size: int):
    for i in range(0, len(x), batch_size):
        yield x[i: i + batch_size]
