"""Deployment reports: bench results (one or more hosts) + export manifests -> reports/<name>/
with report.md, a self-contained index.html, the merged results.json and PNG plots.

``build_report(results_paths, exports_dir, out_dir, name, profiles=None) -> Path``.

The package by job: ``merge`` (results and manifests, read and verified), ``variants`` (the data
model and the p50 rule), ``tables``, ``summary``, ``accuracy``, ``recommend``, ``training``,
``studies`` and ``plots`` (what the report says), ``document`` (the report as plain data),
``formatting``, ``markdown`` and ``html`` (how it is written), ``build`` (putting it together).
"""
from .build import DEFAULT_RESULTS, assemble, build_report, default_name
from .recommendations import make_recommendations
from .merge import load_manifests, load_results_file, merge_results
from .constraints import Constraint
from .recommend import Candidate, Recommendation, recommend
from .variants import MeasuredVariant, collect_variants

__all__ = ["DEFAULT_RESULTS", "Candidate", "Constraint", "MeasuredVariant", "Recommendation", "assemble",
           "build_report", "collect_variants", "default_name", "load_manifests", "load_results_file",
           "make_recommendations", "merge_results", "recommend"]
