"""The metadata embedded in every artifact and the export manifest (docs/interfaces.md).

The same JSON document is stored inside each artifact: TorchScript ``_extra_files["drift_edge.json"]``
and ONNX ``metadata_props["drift_edge"]`` (the keys ``drift_edge.quantize`` uses too), so a file
alone is enough to deploy: config, input spec, ratio pairs, eps, clamp, normalisation, class names,
weights and precision.
"""
from __future__ import annotations

import json
from datetime import datetime, timezone

from .. import __version__, catalog

SCHEMA_VERSION = 1
from ..artifacts import ONNX_METADATA_KEY, TS_EXTRA_FILE  # noqa: F401 - the constants live with the reader
TOOL = f"drift-edge {__version__}"

#: (runtime, precision) -> file name in an export folder: the catalog's ``artifacts`` of every
#: built-in backend (OpenVINO's bf16 record compiles the fp32 IR; its .bin rides with the .xml)
ARTIFACT_NAMES = {(i.runtime, prec): name for i in catalog.builtin_infos() for prec, name in i.artifacts.items()}
CHECKPOINT_NAME = "model.safetensors"


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def model_metadata(model, *, weights: str, params: int | None = None, gflops: float | None = None) -> dict:
    """The manifest-level description of a model, embedded in every artifact."""
    cfg = model.config
    n_bands = cfg.n_bands
    ratios_used = bool(getattr(model, "uses_ratio", True))
    return {
        "schema_version": SCHEMA_VERSION,
        "tool": TOOL,
        "created": now_iso(),
        "arch": cfg.arch,
        "preset": cfg.preset,
        "weights": weights,
        "input": {"name": "bands", "shape": ["N", n_bands, *cfg.input_size], "dtype": "float32",
                  "band_names": cfg.band_names, "scale": "DN/65535"},
        "output": {"name": "logits", "shape": ["N", cfg.num_classes]},
        "ratio_pairs": [list(p) for p in cfg.ratio_pairs],
        "ratios_in_graph": ratios_used,
        "eps": cfg.eps,
        "ratio_clamp": cfg.ratio_clamp,
        "normalization": {"band_mean": cfg.band_mean, "band_std": cfg.band_std,
                          "ratio_mean": cfg.ratio_mean, "ratio_std": cfg.ratio_std},
        "class_names": list(cfg.class_names),
        "config": cfg.to_dict(),
        "params": params,
        "gflops": gflops,
    }


def metadata_json(meta: dict) -> str:
    return json.dumps(meta, sort_keys=True)


def build_manifest(meta: dict, *, checkpoint: dict, eval_info: dict, artifacts: list[dict],
                   host_isa: dict, exported_with: dict | None = None) -> dict:
    """Manifest per docs/interfaces.md: the embedded metadata plus checkpoint, eval, host and artifacts."""
    m = {k: meta[k] for k in ("schema_version", "tool", "created", "arch", "preset", "weights")}
    m["checkpoint"] = checkpoint
    for k in ("input", "output", "ratio_pairs", "eps", "ratio_clamp", "normalization", "class_names",
              "config", "params", "gflops"):
        m[k] = meta[k]
    m["host_isa"] = host_isa
    m["eval"] = eval_info
    if exported_with:
        m["versions"] = exported_with
    m["artifacts"] = artifacts
    return m
