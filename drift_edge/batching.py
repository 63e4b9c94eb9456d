"""Logits of many samples from a function of a few: the one batching loop of every session, the
export's parity check and the int8 builds."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np


def run_batched(run: Callable[[np.ndarray], np.ndarray], x: np.ndarray, batch: int = 64) -> np.ndarray:
    """``run`` (a session's, or any logits function) over ``x``, ``batch`` contiguous
    samples at a time, the float32 logits joined."""
    outs = [np.asarray(run(np.ascontiguousarray(x[i:i + batch])), dtype=np.float32) for i in range(0, len(x), batch)]
    return np.concatenate(outs, 0) if outs else np.zeros((0, 0), np.float32)
