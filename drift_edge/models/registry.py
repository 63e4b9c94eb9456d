"""Model registry: small builder classes registered by name (timm-style)."""
from __future__ import annotations

from typing import Callable

from ..errors import BadInput

_REGISTRY: dict[str, Callable] = {}


def register_model(name: str):
    def deco(builder):
        if name in _REGISTRY:
            raise BadInput(f"model {name!r} is already registered")
        _REGISTRY[name] = builder
        return builder
    return deco


def list_models() -> list[str]:
    # the paper's order: raw-only, ratio-only, concat-fusion, drift
    order = ["raw-only", "ratio-only", "concat-fusion", "drift"]
    return [n for n in order if n in _REGISTRY] + sorted(n for n in _REGISTRY if n not in order)


def get_builder(name: str):
    try:
        return _REGISTRY[name]
    except KeyError:
        raise BadInput(f"unknown architecture {name!r}; valid: {', '.join(list_models())}, all") from None
