"""Model registry: small builder classes registered by name (timm-style), listed in the order
they were registered (``architectures.py`` registers the paper's order: raw-only, ratio-only,
concat-fusion, drift)."""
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
    """Every registered architecture, in registration order."""
    return list(_REGISTRY)


def is_model(name: str) -> bool:
    return name in _REGISTRY


def require_model(name: str) -> str:
    """``name`` when it is registered; else BadInput listing the valid names."""
    if name not in _REGISTRY:
        raise BadInput(f"unknown architecture {name!r}; valid: {', '.join(list_models())}, all")
    return name


def get_builder(name: str):
    return _REGISTRY[require_model(name)]
