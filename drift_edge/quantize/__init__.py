"""Int8 quantisation, backend-neutral: which variants to build (:mod:`.settings`), the one
fallback ladder every runtime's static int8 climbs (:mod:`.fallback` for its stages and rules,
:mod:`.ladder` for the driver, the verdict and the attempts table). Nothing per runtime: each
backend's int8 orchestration lives with it, reached through its build module's ``int8``
(``drift_edge.backends.<runtime>.build``, ``drift_edge.catalog.BackendInfo.builder``)."""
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
