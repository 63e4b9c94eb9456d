"""ONNX export: the dynamo exporter (``torch.onnx.export(dynamo=True)``), the legacy
TorchScript-based exporter only as a recorded fallback.

- dynamic batch axis ``N`` on input ``bands`` and output ``logits``;
- opset ``DEFAULT_OPSET`` (20, torch 2.13's dynamo default) unless asked otherwise; the opset
  actually written is read back from the file and recorded;
- BatchNorm folded: the dynamo exporter's optimiser folds Conv+BN; if any BatchNormalization
  node is left (legacy exporter, other torch versions) the model is re-exported from a PyTorch
  copy with every Conv+BN pair fused (``fold_batchnorm``);
- ``onnx.checker.check_model(full_check=True)``; metadata in ``metadata_props``.
"""
from __future__ import annotations

import copy
import logging
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ...artifacts import ONNX_METADATA_KEY
from ...errors import storage_error
from ...warninglines import DEPRECATIONS, caught_warnings, message_lines

DEFAULT_OPSET = 20
LEGACY_MAX_OPSET = 20
INPUT_NAME, OUTPUT_NAME = "bands", "logits"


class ExportError(RuntimeError):
    pass


# ---------------------------------------------------------------- BatchNorm folding in PyTorch
def fold_batchnorm(model: nn.Module) -> nn.Module:
    """An eval copy of ``model`` with every Conv2d followed by a BatchNorm2d fused into one
    Conv2d (``torch.nn.utils.fusion.fuse_conv_bn_eval``); the BN becomes Identity. Covers
    ``nn.Sequential`` runs (stems, residual mappings, shortcuts) and modules holding ``conv``
    and ``bn`` attributes used in that order (the differential branch, Eq. 6)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    m = copy.deepcopy(model).eval()
    for mod in m.modules():
        if isinstance(mod, nn.Sequential):
            keys = list(mod._modules)
            for a, b in zip(keys, keys[1:]):
                conv, bn = mod._modules[a], mod._modules[b]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    mod._modules[a] = fuse_conv_bn_eval(conv, bn)
                    mod._modules[b] = nn.Identity()
        elif isinstance(getattr(mod, "conv", None), nn.Conv2d) and isinstance(getattr(mod, "bn", None), nn.BatchNorm2d):
            mod.conv = fuse_conv_bn_eval(mod.conv, mod.bn)
            mod.bn = nn.Identity()
    left = [n for n, x in m.named_modules() if isinstance(x, nn.modules.batchnorm._BatchNorm)]
    if left:
        raise ExportError(f"could not fold BatchNorm layers: {', '.join(left[:5])}")
    return m


# ---------------------------------------------------------------- export
@contextmanager
def _quiet_registration_log():
    """The dynamo exporter logs one line per missing optional op library (torchvision); that is
    noise, not a warning about our model. Deprecation warnings are left alone."""
    log = logging.getLogger("torch.onnx._internal.exporter._registration")
    old = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(old)


def _first_line(e: BaseException) -> str:
    s = str(e).strip()
    return f"{type(e).__name__}: {s.splitlines()[0] if s else ''}"[:300]


def _export_dynamo(model, example, path: Path, opset: int) -> None:
    with _quiet_registration_log(), torch.no_grad():
        prog = torch.onnx.export(
            model, (example,), dynamo=True, opset_version=opset, optimize=True,
            input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
            dynamic_shapes=({0: torch.export.Dim("N")},), verbose=False, report=False)
    if prog is None:
        raise ExportError("dynamo exporter returned no program")
    prog.save(str(path), external_data=False)


def _export_legacy(model, example, path: Path, opset: int) -> None:
    with torch.no_grad():
        torch.onnx.export(
            model, (example,), str(path), dynamo=False, opset_version=min(opset, LEGACY_MAX_OPSET),
            input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], do_constant_folding=True,
            dynamic_axes={INPUT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}})


def _count_ops(proto) -> dict[str, int]:
    counts: dict[str, int] = {}
    for node in proto.graph.node:
        counts[node.op_type] = counts.get(node.op_type, 0) + 1
    return dict(sorted(counts.items()))


def export_onnx(model: nn.Module, path: Path, example: torch.Tensor, metadata: str, *,
                opset: int | None = None, force_legacy: str | None = None) -> dict:
    """Export, fold BN if needed, embed metadata, check. Returns the artifact record fields.

    ``force_legacy`` (a reason string) skips the dynamo exporter; used by tests and by users
    whose torch lacks it."""
    import onnx

    opset = int(opset or DEFAULT_OPSET)
    path = Path(path)
    m = copy.deepcopy(model).eval()
    exporter, reason = "dynamo", force_legacy
    with caught_warnings(reemit=True) as caught:
        if reason is None:
            try:
                _export_dynamo(m, example, path, opset)
            except Exception as e:  # noqa: BLE001 - any dynamo failure falls back, with the reason kept
                if storage_error(e) is not None:   # a full or failing disk stops the export
                    raise
                reason = f"dynamo exporter failed: {_first_line(e)}"
        if reason is not None:
            exporter = "legacy"
            path.unlink(missing_ok=True)
            _export_legacy(fold_batchnorm(m), example, path, opset)
        proto = onnx.load(str(path))
        bn_folded_by = "exporter" if exporter == "dynamo" else "pytorch (fuse_conv_bn_eval)"
        if any(n.op_type == "BatchNormalization" for n in proto.graph.node):
            if exporter == "dynamo":
                _export_dynamo(fold_batchnorm(m), example, path, opset)
            else:
                raise ExportError("legacy export of a BN-folded model still has BatchNormalization nodes")
            proto = onnx.load(str(path))
            bn_folded_by = "pytorch (fuse_conv_bn_eval)"
    dep = message_lines(caught, DEPRECATIONS)

    if any(n.op_type == "BatchNormalization" for n in proto.graph.node):
        raise ExportError("BatchNormalization nodes left in the ONNX graph after folding")
    _check_io(proto, model.config)
    del proto.metadata_props[:]
    onnx.helper.set_model_props(proto, {ONNX_METADATA_KEY: metadata})
    proto.doc_string = f"drift-edge export of {model.config.arch} ({model.config.preset})"
    onnx.save_model(proto, str(path))
    onnx.checker.check_model(str(path), full_check=True)
    written = {imp.version for imp in proto.opset_import if imp.domain in ("", "ai.onnx")}
    return {"path": path.name, "runtime": "onnxruntime", "precision": "fp32", "exporter": exporter,
            "fallback_reason": reason, "opset": max(written) if written else None,
            "opset_requested": opset, "bn_folded_by": bn_folded_by, "op_census": _count_ops(proto),
            "deprecations": dep}


def _check_io(proto, cfg) -> None:
    """The artifact takes raw bands only: one input ``bands`` [N, B, H, W], one output."""
    inits = {i.name for i in proto.graph.initializer}
    inputs = [i for i in proto.graph.input if i.name not in inits]
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise ExportError(f"expected one graph input {INPUT_NAME!r}, got {[i.name for i in inputs]}")
    dims = inputs[0].type.tensor_type.shape.dim
    shape = [d.dim_param or d.dim_value for d in dims]
    want = [cfg.n_bands, *cfg.input_size]
    if len(shape) != 4 or shape[1:] != want or not isinstance(shape[0], str):
        raise ExportError(f"graph input shape {shape}, expected [N, {', '.join(map(str, want))}] with dynamic N")
    outs = [o.name for o in proto.graph.output]
    if outs != [OUTPUT_NAME]:
        raise ExportError(f"expected one graph output {OUTPUT_NAME!r}, got {outs}")


def onnx_session(path: Path, threads: int = 1):
    """The deploy session's options (:func:`drift_edge.backends.onnxruntime.session.file_session`) on a staged file."""
    from .session import file_session
    return file_session(path, threads)


def onnx_runner(session):
    def run(x: np.ndarray) -> np.ndarray:
        return session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(x, dtype=np.float32)})[0]
    return run
