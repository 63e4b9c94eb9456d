"""Calibration data: real training samples fed to ONNX Runtime and torch.ao observers."""
from __future__ import annotations

import numpy as np
from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod

from ..errors import BadInput

CALIBRATION_METHODS = {
    "minmax": CalibrationMethod.MinMax,
    "percentile": CalibrationMethod.Percentile,
    "entropy": CalibrationMethod.Entropy,
}


def check_method(calibration: str) -> str:
    key = str(calibration).lower()
    if key not in CALIBRATION_METHODS:
        raise BadInput(f"unknown calibration {calibration!r}; valid: {', '.join(CALIBRATION_METHODS)}")
    return key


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


class NumpyCalibrationReader(CalibrationDataReader):
    """Feeds ``x`` in batches under the model's input name; rewindable."""

    def __init__(self, x: np.ndarray, input_name: str = "bands", batch_size: int = 16):
        self.x = np.asarray(x, dtype=np.float32)
        self.input_name = input_name
        self.batch_size = max(1, int(batch_size))
        self.rewind()

    def get_next(self):
        return next(self._it, None)

    def rewind(self):
        self._it = iter([{self.input_name: b} for b in batches(self.x, self.batch_size)])

    def __len__(self):
        return (len(self.x) + self.batch_size - 1) // self.batch_size
