"""OpenVINO: IR writing and reading with embedded metadata, the fp32 IR export, NNCF int8 builds,
CPU compilation with honest precision labels and thread settings, the executed-graph census and
the deploy session. Which variants are built (fp32, bf16, int8) and how they are judged is decided
by the export above.

Importing this package imports neither openvino nor nncf; every function that needs them calls
``drift_edge.telemetry.disable_telemetry()`` first and imports them then.

- ``availability``: ``openvino_available() -> (bool, reason)``, ``skip_record``, ``versions``
- ``ir``: ``convert_to_ir``, ``save_ir``, ``read_ir_metadata`` (stdlib only), ``verify_ir_weights``
- ``compiled``: ``compile_ir(xml, threads=, precision=)`` -> ``CompiledIR`` (callable, read-back record)
- ``census``: int8 MAC share from the executed graph
- ``export``: ``export_ir`` (the fp32 IR from the validated ONNX)
- ``quantize``: NNCF int8 (``quantize_ir``, ``quantize_ir_accuracy_aware``, ``build_int8_ir``)
- ``session``: ``open_artifact`` (the deploy session of a verified IR)
"""
from .availability import nncf_available, openvino_available, skip_record, versions
from .compiled import (
           PRECISIONS,
           CompiledIR,
           Unsupported,
           bf16_supported,
           compile_ir,
           host_precisions,
)
from .ir import (
           IR_NAMES,
           bin_path,
           convert_to_ir,
           read_ir_metadata,
           read_ir_weights_info,
           save_ir,
           verify_ir_weights,
)

__all__ = [
           "IR_NAMES",
           "PRECISIONS",
           "CompiledIR",
           "Unsupported",
           "bf16_supported",
           "bin_path",
           "compile_ir",
           "convert_to_ir",
           "host_precisions",
           "nncf_available",
           "openvino_available",
           "read_ir_metadata",
           "read_ir_weights_info",
           "save_ir",
           "skip_record",
           "verify_ir_weights",
           "versions",
]
