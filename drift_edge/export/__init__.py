"""Export: fp32 TorchScript and ONNX artifacts, each validated against eager PyTorch, int8
variants via ``drift_edge.quantize``, and a manifest per architecture (docs/interfaces.md).

Modules: ``torchscript`` (trace + freeze), ``onnx_export`` (dynamo exporter, legacy fallback,
BatchNorm folding), ``validate`` (tolerances per preset, parity at batch 1, 2, 7), ``manifest``
(embedded metadata and manifest), ``pipeline`` (``export_arch``).
"""
from .manifest import ARTIFACT_NAMES, ONNX_METADATA_KEY, TS_EXTRA_FILE, model_metadata
from .onnx_export import DEFAULT_OPSET, export_onnx, fold_batchnorm
from .pipeline import FORMATS, QUANT_MODES, export_arch, parse_formats, parse_quantize, resolve_weights
from .torchscript import export_torchscript, load_torchscript
from .validate import TOLERANCES, edge_cases, tolerance_for, validate_artifact

__all__ = ["ARTIFACT_NAMES", "DEFAULT_OPSET", "FORMATS", "ONNX_METADATA_KEY", "TS_EXTRA_FILE", "QUANT_MODES", "TOLERANCES",
           "edge_cases", "export_arch", "export_onnx", "export_torchscript", "fold_batchnorm",
           "load_torchscript", "model_metadata", "parse_formats", "parse_quantize", "resolve_weights",
           "tolerance_for", "validate_artifact"]
