"""Checkpoints: safetensors weights with the model's full description in the header.

A ``.safetensors`` file cannot execute code when loaded. The header's metadata holds one
JSON document (``drift_edge``): model config (architecture, preset, sensor, ratio pairs,
eps, normalisation, class names), metrics, training info and library versions.
Legacy ``.pt`` files are read with ``torch.load(weights_only=True)`` only, so a pickle that
would run code is refused.
"""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import torch

from .errors import BadInput
from .fileio import atomic_write_bytes

FORMAT_VERSION = 1


def library_versions() -> dict:
    import numpy
    v = {"python": platform.python_version(), "torch": torch.__version__, "numpy": numpy.__version__}
    for mod in ("onnx", "onnxruntime", "onnxscript", "fvcore", "safetensors"):
        try:
            v[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional libraries
            pass
    return v


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, *, metrics: dict | None = None,
                    train_info: dict | None = None, weights: str = "trained") -> Path:
    from safetensors.torch import save

    if weights not in ("trained", "random-init"):
        raise BadInput(f"weights must be 'trained' or 'random-init', got {weights!r}")
    meta = {
        "format_version": FORMAT_VERSION,
        "config": model.config.to_dict(),
        "weights": weights,
        "metrics": metrics or {},
        "train_info": train_info or {},
        "versions": library_versions(),
    }
    state = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    data = save(state, metadata={"drift_edge": json.dumps(meta)})
    return atomic_write_bytes(path, data)


def read_checkpoint(path: str | os.PathLike) -> tuple[dict, dict]:
    """Return ``(state_dict, meta)``; any corrupt, truncated or hostile file raises BadInput."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"checkpoint {path} does not exist; train one with `drift-edge train`")
    if path.suffix == ".safetensors":
        return _read_safetensors(path)
    return _read_torch(path)


def _read_safetensors(path: Path):
    from safetensors import safe_open
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # noqa: BLE001 - safetensors raises several types on corruption
        raise BadInput(f"checkpoint {path} is corrupt or truncated ({type(e).__name__}); "
                       "re-create it with `drift-edge train`") from None
    if "drift_edge" not in header:
        raise BadInput(f"checkpoint {path} has no drift-edge metadata; it was not written by drift-edge")
    try:
        meta = json.loads(header["drift_edge"])
    except json.JSONDecodeError:
        raise BadInput(f"checkpoint {path} has malformed metadata") from None
    return state, meta


def _read_torch(path: Path):
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - UnpicklingError, RuntimeError, EOFError...
        reason = "it contains objects other than tensors (a pickle that could run code)" \
            if "weights_only" in str(e) or "Unsupported global" in str(e) else \
            f"it is corrupt or truncated ({type(e).__name__})"
        raise BadInput(f"checkpoint {path} refused: {reason}") from None
    if not isinstance(obj, dict) or "state_dict" not in obj or "meta" not in obj:
        raise BadInput(f"checkpoint {path} is not a drift-edge checkpoint (expected state_dict and meta)")
    meta = obj["meta"]
    if isinstance(meta, str):
        meta = json.loads(meta)
    return obj["state_dict"], meta


def load_checkpoint(path: str | os.PathLike):
    """Rebuild the model from a checkpoint: returns ``(model in eval mode, meta)``."""
    from .models import model_from_config

    state, meta = read_checkpoint(path)
    if meta.get("format_version") != FORMAT_VERSION or "config" not in meta:
        raise BadInput(f"checkpoint {path} has unsupported format {meta.get('format_version')!r}")
    try:
        model = model_from_config(meta["config"])
        missing, unexpected = model.load_state_dict(state, strict=False)
    except (ValueError, RuntimeError, TypeError) as e:
        raise BadInput(f"checkpoint {path} does not match its architecture: {str(e).splitlines()[0]}") from None
    if missing or unexpected:
        raise BadInput(f"checkpoint {path} does not match its architecture: "
                       f"{len(missing)} missing and {len(unexpected)} unexpected tensors")
    for k, v in state.items():
        if v.is_floating_point() and not torch.isfinite(v).all():
            raise BadInput(f"checkpoint {path} holds non-finite values in {k}")
    model.eval()
    return model, meta
