"""The graph an artifact's bytes hold, against the precision its record says: an ONNX graph's
op types read from the protobuf wire format with the standard library (the slim deploy install
has no onnx), an OpenVINO IR's FakeQuantize layers and 8-bit constants."""
from __future__ import annotations

from .embedded import parse_ir_xml
from .errors import BadInput
from .records import ArtifactRecord

#: ONNX ops only a quantised graph has: quantise/dequantise, the integer and QLinear kernels (the
#: int8 compute ops of drift_edge.backends.onnx_graph among them), and dynamic quantisation
ONNX_QUANTISED_OPS = ("QuantizeLinear", "DequantizeLinear", "ConvInteger", "MatMulInteger", "QGemm")
ONNX_QUANTISED_PREFIXES = ("QLinear", "DynamicQuantize")
#: element types of an IR constant that hold quantised weights (NNCF compresses int8 weights to i8)
IR_QUANTISED_TYPES = ("i8", "u8", "i4", "u4")


def _varint(buf: memoryview, i: int) -> tuple[int, int]:
    out = shift = 0
    while True:
        if i >= len(buf) or shift > 63:
            raise ValueError("truncated varint")
        b = buf[i]
        out |= (b & 0x7F) << shift
        i += 1
        if b < 0x80:
            return out, i
        shift += 7


def _pb_messages(buf: memoryview, field: int):
    """The length-delimited values of ``field`` in one protobuf message; every other field is
    stepped over by its wire type (a 100 MB initializer is one length, never read)."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        wire = key & 7
        if wire == 0:
            _, i = _varint(buf, i)
        elif wire in (1, 5):
            i += 8 if wire == 1 else 4
        elif wire == 2:
            n, i = _varint(buf, i)
            if i + n > len(buf):
                raise ValueError("truncated field")
            if key >> 3 == field:
                yield buf[i:i + n]
            i += n
        else:
            raise ValueError(f"wire type {wire}")
    if i != len(buf):
        raise ValueError("truncated field")


def onnx_op_types(data: bytes, label: str = "model") -> dict[str, int]:
    """``{op_type: count}`` of the nodes of an ONNX model's main graph, read from the protobuf wire
    format of ``data`` (ModelProto.graph = 7, GraphProto.node = 1, NodeProto.op_type = 4) with the
    standard library: the slim deploy install, which ships no onnx, reads the same census. Linear in
    the number of fields, never in the weights' bytes."""
    from collections import Counter
    ops: Counter = Counter()
    try:
        for graph in _pb_messages(memoryview(data), 7):
            for node in _pb_messages(graph, 1):
                op = b""
                for v in _pb_messages(node, 4):
                    op = bytes(v)
                ops[op.decode("utf-8", "replace")] += 1
    except ValueError:
        raise BadInput(f"{label}: corrupt or not an ONNX model (its protobuf encoding is broken)") from None
    return dict(ops)


def _onnx_census(data: bytes, label: str) -> tuple[str, str]:
    ops = onnx_op_types(data, label)
    quantised = {op: n for op, n in ops.items() if op in ONNX_QUANTISED_OPS or op.startswith(ONNX_QUANTISED_PREFIXES)}
    if not quantised:
        return "float", (f"an fp32 graph: no {', '.join(ONNX_QUANTISED_OPS[:2])}, QLinear* or *Integer op among its "
                         f"{sum(ops.values())} nodes")
    kind = "int8-dynamic" if any(op.startswith("DynamicQuantize") for op in quantised) else "int8-static"
    return kind, f"an {kind} graph: " + ", ".join(f"{op} {n}" for op, n in sorted(quantised.items()))


def _ir_census(data: bytes, label: str) -> tuple[str, str]:
    root = parse_ir_xml(label, data)
    layers = list(root.iter("layer"))
    fq = sum(1 for layer in layers if layer.get("type") == "FakeQuantize")
    q8 = sum(1 for layer in layers if layer.get("type") == "Const"
             and any(d.get("element_type") in IR_QUANTISED_TYPES for d in layer.findall("data")))
    if not fq and not q8:
        return "float", f"a float IR: no FakeQuantize layer and no 8-bit constant among its {len(layers)} layers"
    return "int8-static", f"an int8 IR: {fq} FakeQuantize layers, {q8} 8-bit constants"


#: the census of each format whose graph is read without its runtime: (data, label) -> (kind, what it holds)
_CENSUS = {"onnxruntime": _onnx_census, "openvino": _ir_census}


def census_mismatch(rec: ArtifactRecord, data: bytes, label: str) -> str | None:
    """The graph in ``data`` (a record's verified file) must be of the record's precision: an
    ``int8-static`` / ``int8-dynamic`` ONNX graph holds quantised ops of that kind and an ``fp32``
    one none; an OpenVINO ``int8-static`` IR holds FakeQuantize layers or 8-bit constants and an
    ``fp32``/``bf16`` one (the same float IR) neither. Else one line naming the record, its
    precision and what the file holds (None where they agree): a manifest edited to point its int8
    record at the fp32 file would have the float graph timed and labelled int8. Other formats
    carry no census here (TorchScript and ``.pt2`` records are signed: :mod:`drift_edge.trust`)."""
    census = _CENSUS.get(rec.runtime)
    if census is None:
        return None
    kind, holds = census(data, label)
    want = "float" if rec.precision in ("fp32", "bf16") else rec.precision
    if kind == want:
        return None
    return (f"{label}: its manifest record is {rec.runtime} {rec.precision}, but the file holds {holds}; "
            "the manifest or the file was changed: re-export it")
