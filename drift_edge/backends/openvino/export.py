"""OpenVINO's fp32 export: the IR (``model.xml``/``.bin``, fp32 weights) converted from the validated
fp32 ONNX, with the export's metadata embedded and the precision it is compiled for by default
(``f32``). Its validation (parity, retention) and its bf16 and int8 variants are decided above."""
from __future__ import annotations

from pathlib import Path

from .availability import versions
from .ir import IR_NAMES, convert_onnx, save_ir


def export_ir(onnx_fp32, xml: Path | None = None, metadata: dict | None = None):
    """Convert ``onnx_fp32`` and save it as the fp32 IR ``xml`` (default: ``model.xml`` beside
    the ONNX). Returns the ``openvino.Model`` (the input of the int8 builds)."""
    xml = Path(onnx_fp32).with_name(IR_NAMES["fp32"]) if xml is None else Path(xml)
    model = convert_onnx(onnx_fp32)
    save_ir(model, xml, {**(metadata or {}), "precision": "fp32",
                         "openvino": {"version": versions().get("openvino"), "inference_precision": "f32"}})
    return model
