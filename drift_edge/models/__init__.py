"""Registry, presets and builders for the four DRIFT architectures."""
from __future__ import annotations

from ..errors import BadInput
from . import architectures  # noqa: F401  (registers the four builders)
from .config import ModelConfig
from .presets import PRESETS, PUBLISHED, get_preset, list_presets
from .registry import get_builder, is_model, list_models, register_model, require_model


def make_config(name: str, preset: str = "tiny", **overrides) -> ModelConfig:
    """The config of architecture ``name`` at a preset, any field overridden by keyword."""
    require_model(name)
    kw = get_preset(preset)
    kw.update(overrides)
    return ModelConfig(arch=name, preset=preset, **kw)


def create_model(name: str, preset: str = "tiny", **overrides):
    """Build architecture ``name`` with a preset's settings, any field overridden by keyword."""
    cfg = make_config(name, preset, **overrides)
    return get_builder(name)(cfg)


def model_from_config(cfg: ModelConfig | dict):
    if isinstance(cfg, dict):
        cfg = ModelConfig.from_dict(cfg)
    return get_builder(cfg.arch)(cfg)


def resolve_archs(arch: str | list[str]) -> list[str]:
    names = arch if isinstance(arch, list) else [a.strip() for a in arch.split(",") if a.strip()]
    if not names:
        raise BadInput(f"no architecture given; valid: {', '.join(list_models())}, all")
    if "all" in names:
        return list_models()
    for n in names:
        require_model(n)
    return names


__all__ = ["ModelConfig", "PRESETS", "PUBLISHED", "create_model", "get_preset", "is_model", "list_models",
           "list_presets", "make_config", "model_from_config", "register_model", "require_model", "resolve_archs"]
