"""Int8 quantisation, backend-neutral: which variants to build (:mod:`.settings`), the one
fallback ladder every runtime's static int8 climbs (:mod:`.fallback` for its stages and rules,
:mod:`.ladder` for the driver, the verdict and the attempts table). Nothing per runtime: each
backend's int8 build lives with it (``drift_edge.backends.<runtime>.build``'s ``int8``: ONNX
Runtime and TorchScript in ``backends/onnxruntime/variants.py``, PT2E in ``backends/pt2/int8.py``,
NNCF in ``backends/openvino/int8.py``, ExecuTorch in ``backends/executorch/int8.py``)."""
from .ladder import passes, shown_stats, tolerance_status
from .settings import MODES, SENSITIVE_SCOPES, QuantSettings, artifact_name

__all__ = [
           "MODES",
           "SENSITIVE_SCOPES",
           "QuantSettings",
           "artifact_name",
           "passes",
           "shown_stats",
           "tolerance_status",
]
