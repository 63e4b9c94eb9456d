"""Int8 quantisation (dynamic and static, TorchScript and ONNX Runtime) with coverage
(int8 MAC share, op census before and after ONNX Runtime's optimisation, float islands) and
accuracy retention against fp32."""
from .activation import ACTIVATION_CHOICES, TimingPlan, choose_activation, pick_activation
from .census import float_module_macs, module_path, nodes_in_scopes, onnx_census, qdq_unwrapped_convs, torch_census
from .ort_census import optimized_graph, ort_optimized_census
from .variants import MODES, SENSITIVE_SCOPES, QuantSettings, artifact_name, judge, passes, quantize_variants

__all__ = [
           "ACTIVATION_CHOICES",
           "MODES",
           "SENSITIVE_SCOPES",
           "QuantSettings",
           "TimingPlan",
           "artifact_name",
           "choose_activation",
           "float_module_macs",
           "judge",
           "module_path",
           "nodes_in_scopes",
           "onnx_census",
           "optimized_graph",
           "ort_optimized_census",
           "passes",
           "pick_activation",
           "qdq_unwrapped_convs",
           "quantize_variants",
           "torch_census",
]
