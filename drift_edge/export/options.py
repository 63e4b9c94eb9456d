"""What an export may be asked to build: the formats (the catalog's), the int8 modes, the
presets it trains a missing checkpoint for."""
from __future__ import annotations

from .. import catalog
from ..errors import BadInput

#: the built-in formats (drift_edge.catalog); a backend plugin adds its own (drift_edge.catalog.formats)
FORMATS = catalog.builtin_formats()
#: what ``drift-edge export`` writes without --formats (the catalog's ``default_format``; a C++
#: compile per model tied to this CPU's ISA, or a file for another CPU family, is opt-in)
DEFAULT_FORMATS = catalog.default_formats()
QUANT_MODES = ("dynamic", "static")
TRAINABLE_PRESETS = ("tiny", "edge")


def parse_formats(formats) -> tuple[str, ...]:
    from ..catalog import formats as known_formats
    known = known_formats()
    items = [f.strip() for f in (formats.split(",") if isinstance(formats, str) else formats) if f.strip()]
    bad = [f for f in items if f not in known]
    if bad or not items:
        raise BadInput(f"unknown format(s) {', '.join(bad) or '(none)'}; valid: {', '.join(known)}")
    for b in catalog.built_for(items):
        for need in b.requires:
            if need not in items:
                raise BadInput(f"--formats {b.format} is built from the validated fp32 {need.upper()}: "
                               f"add {need} to --formats")
    return tuple(dict.fromkeys(items))


def parse_quantize(quantize) -> tuple[str, ...]:
    if quantize is None:
        return ()
    items = [q.strip() for q in (quantize.split(",") if isinstance(quantize, str) else quantize) if q.strip()]
    if items == ["none"] or not items:
        return ()
    bad = [q for q in items if q not in QUANT_MODES]
    if bad:
        raise BadInput(f"unknown quantisation mode(s) {', '.join(bad)}; valid: dynamic, static, none")
    return tuple(dict.fromkeys(items))
