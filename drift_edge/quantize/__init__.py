"""Int8 quantisation (dynamic and static, TorchScript and ONNX Runtime) with coverage
(int8 MAC share, op census, float islands) and accuracy retention against fp32."""
from .census import float_module_macs, module_path, nodes_in_scopes, onnx_census, qdq_unwrapped_convs, torch_census
from .variants import MODES, SENSITIVE_SCOPES, artifact_name, passes, quantize_variants

__all__ = ["quantize_variants", "onnx_census", "torch_census", "float_module_macs", "module_path",
           "nodes_in_scopes", "qdq_unwrapped_convs", "artifact_name", "passes", "MODES",
           "SENSITIVE_SCOPES"]
