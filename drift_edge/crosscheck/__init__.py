"""ONNX artifacts exported on x86, checked on another CPU's kernels (docs/arm.md).

``drift-edge reference`` (:mod:`drift_edge.crossref`, on the x86 host that exported) writes a
*reference bundle*: ``reference.json`` and ``reference.npz`` holding the held-out samples, the
fp32 eager PyTorch logits and the x86 deploy-session logits of every ONNX Runtime artifact.
``drift-edge-deploy crosscheck`` (this module, on the board or the emulated Arm lane) loads the same
artifacts through :func:`drift_edge.runtime.load` and measures, on this host's kernels:

- fp32: the largest absolute logit difference from x86 on the parity samples (within
  :data:`FP32_ATOL`) and the top-1 agreement;
- int8 (and any reduced precision): the top-1 agreement with x86's int8 logits on the held-out
  samples (at least :data:`MIN_TOP1_AGREEMENT`), and the accuracy retention against the fp32
  PyTorch reference judged by :func:`drift_edge.retention.compare` at the bundle's tolerance, the
  rule every verdict of drift-edge follows, beside the same figure of the x86 logits.

numpy, onnxruntime (through ``drift_edge.runtime``) and the standard library only: this module is
part of the slim ``drift-edge-runtime`` distribution, which has no torch, onnx or tqdm.

One job per module: ``bundle`` (the reference bundle and its reader), ``check`` (the measurements
on this host), ``results`` (the results document read back).
"""
from __future__ import annotations

from .bundle import (BATCH, FP32_ATOL, KIND, MIN_TOP1_AGREEMENT, REFERENCE_JSON, REFERENCE_KIND, REFERENCE_NPZ,
                     SCHEMA_VERSION, Bundle, ReferenceArtifact, ReferenceExport, read_bundle)
from .check import console_table, crosscheck, row_passed
from .results import validate_results

__all__ = ["BATCH", "FP32_ATOL", "KIND", "MIN_TOP1_AGREEMENT", "REFERENCE_JSON", "REFERENCE_KIND", "REFERENCE_NPZ",
           "SCHEMA_VERSION", "Bundle", "ReferenceArtifact", "ReferenceExport", "console_table", "crosscheck",
           "read_bundle", "row_passed", "validate_results"]
