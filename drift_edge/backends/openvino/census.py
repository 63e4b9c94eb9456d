"""What a compiled OpenVINO model really runs in int8: MAC-weighted, from the executed graph.

MACs per Convolution / GroupConvolution / MatMul of the IR at batch 1 (from its static shapes);
a layer counts as int8 when the compiled (runtime) graph executes it with ``u8``/``i8`` runtime
precision. The runtime graph names the IR layers each executed layer came from
(``originalLayersNames``), which ties the two together.
"""
from __future__ import annotations

from math import prod

from .compiled import COMPUTE_LAYERS

_MAC_OPS = ("Convolution", "GroupConvolution", "MatMul")


def _static(shape) -> list[int] | None:
    if not shape.is_static:
        return None
    return [int(d.get_length()) for d in shape]


def layer_macs(ov_model) -> dict[str, int]:
    """Friendly name -> MACs at batch 1 for every Convolution / GroupConvolution / MatMul."""
    import openvino as ov
    m = ov_model.clone()
    ps = list(m.input(0).get_partial_shape())
    ps[0] = ov.Dimension(1)
    m.reshape({0: ov.PartialShape(ps)})
    out = {}
    for op in m.get_ops():
        kind = op.get_type_name()
        if kind not in _MAC_OPS:
            continue
        o = _static(op.get_output_partial_shape(0))
        w = _static(op.get_input_partial_shape(1))
        a = _static(op.get_input_partial_shape(0))
        if o is None or w is None or a is None:
            continue
        if kind == "Convolution":          # w [Cout, Cin, kh, kw]
            macs = prod(o[1:]) * prod(w[1:])
        elif kind == "GroupConvolution":   # w [G, Cout/G, Cin/G, kh, kw]
            macs = prod(o[1:]) * prod(w[2:])
        else:                              # MatMul: out [.., M, N], reduction K from A
            attrs = op.get_attributes()
            k = a[-2] if attrs.get("transpose_a") else a[-1]
            macs = prod(o) * k
        out[op.get_friendly_name()] = int(macs)
    return out


def int8_mac_share(compiled, ov_model) -> dict:
    """``{"macs_total", "macs_int8", "int8_mac_share", "float_layers"}`` of a compiled model.

    ``float_layers`` lists the IR layers (with MACs) that the compiled model runs in float."""
    macs = layer_macs(ov_model)
    int8, seen = set(), set()
    for op in compiled.get_runtime_model().get_ops():
        info = op.get_rt_info()
        try:
            layer = info["layerType"].astype(str)
            prec = info["runtimePrecision"].astype(str)
            names = [n.strip() for n in info["originalLayersNames"].astype(str).split(",") if n.strip()]
        except Exception:  # noqa: BLE001
            continue
        if layer not in COMPUTE_LAYERS:
            continue
        for n in names:
            while n not in macs and "/" in n:   # low-precision passes rename: "x/DequantizationMultiply"
                n = n.rsplit("/", 1)[0]
            if n in macs:
                seen.add(n)
                if prec in ("u8", "i8"):
                    int8.add(n)
    total = sum(macs.values())
    done = sum(macs[n] for n in int8)
    floats = sorted(n for n in macs if n not in int8)
    return {"macs_total": total, "macs_int8": done, "int8_mac_share": (done / total) if total else None,
            "float_layers": floats[:50], "n_float_layers": len(floats), "n_layers": len(macs)}
