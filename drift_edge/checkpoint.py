"""Checkpoints: safetensors weights with the model's full description in the header.

A ``.safetensors`` file cannot execute code when loaded. The header's metadata holds one
JSON document (``drift_edge``): model config (architecture, preset, sensor, ratio pairs,
eps, normalisation, class names), metrics, training info and library versions.
Legacy ``.pt`` files are read with ``torch.load(weights_only=True)`` only, so a pickle that
would run code is refused.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import torch

from .errors import BadInput
from .fileio import atomic_write_bytes

FORMAT_VERSION = 1


def library_versions() -> dict:
    """The versions a checkpoint records: :func:`drift_edge.hostinfo.library_versions` (read from
    the installed distributions, nothing imported)."""
    from .hostinfo import library_versions as _versions
    return _versions()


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
    except (json.JSONDecodeError, RecursionError):
        raise BadInput(f"checkpoint {path} has malformed metadata") from None
    return state, validate_meta(meta, path)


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
        try:
            meta = json.loads(meta)
        except (json.JSONDecodeError, RecursionError):
            raise BadInput(f"checkpoint {path} has malformed metadata") from None
    state = obj["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise BadInput(f"checkpoint {path}: state_dict must map names to tensors")
    return state, validate_meta(meta, path)


# --- metadata validation: types and bounded sizes, before anything is built from it -----------
MAX_CLASSES = 1000
MAX_INPUT_SIDE = 4096
MAX_WIDTH = 4096
MAX_BLOCKS = 64


def _num(v, lo=None, hi=None, *, lo_open=False) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return False
    return not ((lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi))


def _int(v, lo=None, hi=None) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and _num(v, lo, hi)


def _config_problem(c) -> str | None:
    from .models import list_models
    if not isinstance(c, dict):
        return "config must be an object"
    if c.get("arch") not in list_models():
        return f"config.arch must be one of {', '.join(list_models())}, got {c.get('arch')!r}"
    for k in ("preset", "sensor"):
        if not isinstance(c.get(k), str):
            return f"config.{k} must be a string, got {c.get(k)!r}"
    bb = c.get("backbone")
    if not isinstance(bb, dict):
        return "config.backbone must be an object"
    if not isinstance(bb.get("block", "basic"), str) or not isinstance(bb.get("stem", "imagenet"), str):
        return "config.backbone.block and .stem must be strings"
    layers = bb.get("layers", [2, 2, 2, 2])
    if not (isinstance(layers, list) and 1 <= len(layers) <= 8 and all(_int(n, 1, MAX_BLOCKS) for n in layers)):
        return f"config.backbone.layers must be 1-8 block counts in 1..{MAX_BLOCKS}, got {layers!r}"
    if not _int(bb.get("width", 64), 1, MAX_WIDTH):
        return f"config.backbone.width must be an integer in 1..{MAX_WIDTH}, got {bb.get('width')!r}"
    size = c.get("input_size")
    if not (isinstance(size, list) and len(size) == 2 and all(_int(v, 8, MAX_INPUT_SIDE) for v in size)):
        return f"config.input_size must be [H, W] with both in 8..{MAX_INPUT_SIDE}, got {size!r}"
    pairs = c.get("ratio_pairs")
    if not (pairs in (None, "all") or (isinstance(pairs, list) and len(pairs) <= 10_000 and all(
            isinstance(p, list) and len(p) == 2 and all(_int(i, 0, 1023) for i in p) for p in pairs))):
        return "config.ratio_pairs must be a list of [p, q] band indices"
    if "eps" in c and not _num(c["eps"], 0.0, 1.0, lo_open=True):
        return f"config.eps must be a finite number in (0, 1], got {c['eps']!r}"
    if c.get("ratio_clamp") is not None and not _num(c["ratio_clamp"], 0.0, lo_open=True):
        return f"config.ratio_clamp must be a positive number or null, got {c['ratio_clamp']!r}"
    if not _int(c.get("num_classes", 2), 2, MAX_CLASSES):
        return f"config.num_classes must be an integer in 2..{MAX_CLASSES}, got {c.get('num_classes')!r}"
    names = c.get("class_names", [])
    if not (isinstance(names, list) and all(isinstance(n, str) and n for n in names) and len(set(names)) == len(names)):
        return "config.class_names must be a list of distinct, non-empty names"
    if not _int(c.get("head_hidden", 256), 1, 1 << 16):
        return f"config.head_hidden must be an integer in 1..65536, got {c.get('head_hidden')!r}"
    if not _num(c.get("head_dropout", 0.2), 0.0, 1.0):
        return f"config.head_dropout must be a number in [0, 1], got {c.get('head_dropout')!r}"
    if not isinstance(c.get("diff_groups", "full"), str):
        return "config.diff_groups must be a string"
    for k in ("band_mean", "band_std", "ratio_mean", "ratio_std"):
        v = c.get(k)
        if v is None:
            continue
        lo = 0.0 if k.endswith("std") else None
        if not (isinstance(v, list) and len(v) <= 10_000 and all(_num(x, lo, lo_open=lo is not None) for x in v)):
            return f"config.{k} must be a list of finite numbers{' > 0' if lo is not None else ''} or null"
    return None


_TRAIN_INFO_INT = {"seed": (-(2 ** 63), 2 ** 63 - 1), "data_seed": (0, 2 ** 32 - 1), "n_samples": (1, None),
                   "n_train": (0, None), "n_val": (0, None), "n_test": (0, None), "epochs_run": (0, 10 ** 6),
                   "epochs_max": (0, 10 ** 6), "world_size": (1, 1 << 20)}


def _train_info_problem(ti) -> str | None:
    from .data import MAX_N_SAMPLES
    if not isinstance(ti, dict):
        return "train_info must be an object"
    for k, (lo, hi) in _TRAIN_INFO_INT.items():
        hi = MAX_N_SAMPLES if hi is None else hi
        if k in ti and not _int(ti[k], lo, hi):
            return f"train_info.{k} must be an integer in {lo}..{hi}, got {ti[k]!r}"
    for k in ("data", "source", "split"):
        if k in ti and not isinstance(ti[k], str):
            return f"train_info.{k} must be a string, got {ti[k]!r}"
    if "seconds_per_epoch" in ti and not _num(ti["seconds_per_epoch"], 0.0):
        return f"train_info.seconds_per_epoch must be a non-negative number, got {ti['seconds_per_epoch']!r}"
    for k, t in (("recipe", dict), ("history", list)):
        if k in ti and not isinstance(ti[k], t):
            return f"train_info.{k} must be a{'n object' if t is dict else ' list'}"
    if "data_spec" in ti:
        from .data import check_spec
        try:
            check_spec(ti["data_spec"])
        except BadInput as e:
            return f"train_info.{e}"
    return None


def min_params(config: dict) -> int:
    """A lower bound of the parameter count of the model a (validated) config describes: every
    residual block of stage i has at least one 3x3 conv of ``width * 2**i`` channels in and out,
    per stream; DRIFT's full differential conv is 3x3 at D channels. Lets a checkpoint be refused
    before a hostile config makes the model allocate far more memory than the file holds."""
    from .models.backbones import BackboneSpec

    bb = dict(config["backbone"])
    bb["layers"] = tuple(bb.get("layers", (2, 2, 2, 2)))
    try:
        spec = BackboneSpec(**bb)
    except (TypeError, ValueError):
        return 0            # model_from_config refuses it with its own message
    streams = 2 if config["arch"] in ("concat-fusion", "drift") else 1
    n = streams * sum(int(k) * 9 * (spec.width * 2 ** i) ** 2 for i, k in enumerate(spec.layers))
    if config["arch"] == "drift" and config.get("diff_groups", "full") == "full":
        n += 9 * spec.out_channels ** 2
    return n


def validate_meta(meta, path) -> dict:
    """The checkpoint header's metadata when its types and sizes are sane; else BadInput naming
    the field. Bounds (classes, input size, width, depth, dataset size) keep a hostile header
    from making a command build a huge model or generate a huge dataset."""
    def bad(why):
        return BadInput(f"checkpoint {path}: {why}; re-create it with `drift-edge train`")

    if not isinstance(meta, dict):
        raise bad(f"metadata must be a JSON object, got {type(meta).__name__}")
    if meta.get("format_version") != FORMAT_VERSION or isinstance(meta.get("format_version"), bool):
        raise BadInput(f"checkpoint {path} has unsupported format {meta.get('format_version')!r}")
    why = _config_problem(meta.get("config"))
    if why:
        raise bad(why)
    if meta.get("weights", "trained") not in ("trained", "random-init"):
        raise bad(f"weights must be 'trained' or 'random-init', got {meta.get('weights')!r}")
    for k in ("metrics", "versions"):
        if k in meta and not isinstance(meta[k], dict):
            raise bad(f"{k} must be an object")
    why = _train_info_problem(meta.get("train_info", {}))
    if why:
        raise bad(why)
    return meta


def load_checkpoint(path: str | os.PathLike):
    """Rebuild the model from a checkpoint: returns ``(model in eval mode, meta)``."""
    from .models import model_from_config

    state, meta = read_checkpoint(path)
    held = sum(int(v.numel()) for v in state.values())
    least = min_params(meta["config"])
    if least > held:
        raise BadInput(f"checkpoint {path} does not match its architecture: its config describes a model of at "
                       f"least {least:,} parameters, the file holds {held:,} values; re-create it with "
                       "`drift-edge train`")
    try:
        model = model_from_config(meta["config"])
        model.load_state_dict(state, strict=True)
    except (ValueError, RuntimeError, TypeError, KeyError) as e:
        raise BadInput(f"checkpoint {path} does not match its architecture: {_first_line(e)}") from None
    for k, v in state.items():
        if v.is_floating_point() and not torch.isfinite(v).all():
            raise BadInput(f"checkpoint {path} holds non-finite values in {k}")
    model.eval()
    return model, meta


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__
