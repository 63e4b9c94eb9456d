"""Export, backend-neutral: one loop over the catalog's backends (``drift_edge.catalog``), each
artifact built by its backend's Builder verbs (``drift_edge.backends.<runtime>.build``: fp32
export, embedded metadata, the file session that deploys, int8 along the one ladder) and
validated against eager PyTorch through that session, and a manifest per architecture
(docs/interfaces.md).

Modules: ``validate`` (tolerances per preset, parity at batch 1, 2, 7), ``manifest`` (embedded
metadata and manifest), ``pipeline`` (``export_arch``).
"""
from .manifest import ARTIFACT_NAMES, ONNX_METADATA_KEY, TS_EXTRA_FILE, model_metadata
from .options import FORMATS, QUANT_MODES, parse_formats, parse_quantize
from .pipeline import export_arch
from .weights import resolve_weights
from ..parity import TOLERANCES, edge_cases, tolerance_for, validate_artifact

__all__ = ["ARTIFACT_NAMES", "FORMATS", "ONNX_METADATA_KEY", "TS_EXTRA_FILE", "QUANT_MODES", "TOLERANCES",
           "edge_cases", "export_arch",
           "model_metadata", "parse_formats", "parse_quantize", "resolve_weights",
           "tolerance_for", "validate_artifact"]
