"""Export, backend-neutral: every format's artifact validated against eager PyTorch through the
backend's session, int8 variants via ``drift_edge.quantize``, and a manifest per architecture
(docs/interfaces.md). Each format's writer lives with its runtime
(``drift_edge.backends.<runtime>.export``: TorchScript trace + freeze; ONNX dynamo exporter, legacy
fallback, BatchNorm folding; AOTInductor packages).

Modules: ``validate`` (tolerances per preset, parity at batch 1, 2, 7), ``manifest`` (embedded
metadata and manifest), ``openvino`` (the IR's fp32/bf16/int8 variants), ``pipeline``
(``export_arch``).
"""
from ..backends.onnxruntime.export import DEFAULT_OPSET, export_onnx, fold_batchnorm
from ..backends.torchscript.export import export_torchscript
from .manifest import ARTIFACT_NAMES, ONNX_METADATA_KEY, TS_EXTRA_FILE, model_metadata
from .pipeline import FORMATS, QUANT_MODES, export_arch, parse_formats, parse_quantize, resolve_weights
from .validate import TOLERANCES, edge_cases, tolerance_for, validate_artifact

__all__ = ["ARTIFACT_NAMES", "DEFAULT_OPSET", "FORMATS", "ONNX_METADATA_KEY", "TS_EXTRA_FILE", "QUANT_MODES", "TOLERANCES",
           "edge_cases", "export_arch", "export_onnx", "export_torchscript", "fold_batchnorm",
           "model_metadata", "parse_formats", "parse_quantize", "resolve_weights",
           "tolerance_for", "validate_artifact"]
