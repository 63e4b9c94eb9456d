"""Robustness of every deployed variant under controlled acquisition perturbations.

For each artifact listed in the export manifests (fp32 and int8, TorchScript and ONNX Runtime),
accuracy on the held-out split under each perturbation of :func:`drift_edge.perturb.standard_suite`,
with *the same perturbed inputs for every variant* (one seeded generator per perturbation), plus
"robustness retention" of each int8 variant against the fp32 artifact of the same runtime:
accuracy under a perturbation relative to fp32's accuracy under that same perturbation, and
top-1 agreement with fp32's predictions on the same perturbed inputs.

Everything here works from predictions (logits), never from stored summary numbers.

One job per module: ``run`` (the study), ``schema`` (its document read back), ``render``
(Markdown and the plot).
"""
from __future__ import annotations

from .render import markdown, plot_png, random_init_warning
from .run import (DEFAULT_JSON, EVALUATED_STATUSES, SCHEMA_VERSION, Predictor, evaluate_predictions,
                  find_variants, load_predictor, perturb_all, perturbation_seed, retention_summary, run_robustness)
from .schema import validate_robustness

__all__ = ["DEFAULT_JSON", "EVALUATED_STATUSES", "SCHEMA_VERSION", "Predictor", "evaluate_predictions", "find_variants",
           "load_predictor", "markdown", "perturb_all", "perturbation_seed", "plot_png", "random_init_warning",
           "retention_summary", "run_robustness", "validate_robustness"]
