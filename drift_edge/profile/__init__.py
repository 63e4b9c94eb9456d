"""``drift-edge profile``: where the time of a deployed variant goes, layer by layer.

- :mod:`.worker`: the child process (deploy session p50, then the backend's profiler);
- :mod:`.layers`: executed nodes -> the model's layers and layer groups;
- :mod:`.aggregate`: per-node rows -> layer and group sums, precision and kernel executed;
- :mod:`.compare`: fp32 against int8 per group, and the gap to the host's int8 peak;
- :mod:`.sqnr`: ONNX Runtime's per-layer SQNR of int8 activations;
- :mod:`.run`: the parent (discovery, workers, the document); :mod:`.tables`: its tables.

The profilers themselves are the backends' (``backends/<runtime>/profile.py``).
"""
from .run import KIND, SCHEMA_VERSION, run_profile

__all__ = ["KIND", "SCHEMA_VERSION", "run_profile"]
