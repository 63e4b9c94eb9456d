"""Int8 quantisation, backend-neutral: which variants to build (:mod:`.settings`), the one
fallback ladder every runtime's static int8 climbs (:mod:`.fallback` for its stages,
:mod:`.ladder` for the driver, the verdict and the attempts table), and the orchestration per
runtime, each building its attempts through its backend (``drift_edge.backends.<runtime>.quantize``):
:mod:`.variants` (ONNX Runtime and TorchScript, with :mod:`.builds`), :mod:`.pt2e` (PT2E
``.pt2``), :mod:`.openvino` (NNCF IR)."""
from .ladder import passes, shown_stats, tolerance_status
from .settings import MODES, SENSITIVE_SCOPES, QuantSettings, artifact_name
from .variants import judge, quantize_variants

__all__ = [
           "MODES",
           "SENSITIVE_SCOPES",
           "QuantSettings",
           "artifact_name",
           "judge",
           "passes",
           "quantize_variants",
           "shown_stats",
           "tolerance_status",
]
