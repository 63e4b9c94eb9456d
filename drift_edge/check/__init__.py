"""Budgets against bench results: verdicts, re-measurement of breaches, calibration.

Every latency verdict uses the median over rounds (``round_p50_ms`` / ``round_p90_ms`` of a
record), so one disturbed round cannot fail a budget; a breach is re-measured (only the
variants involved, ``measure.remeasure_rounds`` more rounds) and judged on the median over all
rounds before it fails.

Accuracy budgets are judged on what ``check`` measured itself (:func:`measure_accuracy`: the
variant through the deploy session on the export's held-out samples, against fp32 PyTorch,
stored as ``retention_measured``), never on the figure the manifest claims (``retention``, shown
beside it): through :func:`drift_edge.retention.verdict` at ``max_drop_pts`` on the paired counts
(both_right, b, c, both_wrong): within the budget -> pass; beyond it and significantly so ->
FAIL (exit 1); beyond it but not significantly -> ``inconclusive``, printed with the drop's
interval, the McNemar p and the samples that would decide, and not a failure (exit 0). With no
measurement (the export is not at hand) the budget is ``missing`` (exit 2); random-init weights
give ``n/a``.
"""
from .calibrate import calibrate, write_profile
from .measure import exports_at_hand, measure_accuracy, measure_profile, profile_rule, stale_records
from .remeasure import breached_keys, check, merge
from .summary import failure_summary, format_verdicts, host_class_notes, inconclusive_summary, missing_summary
from .verdicts import (FAIL, INCONCLUSIVE, LATENCY_KINDS, MISSING, NA, NO_BUDGET, PAIRED, PASS, evaluate, exit_code, outcome,
                       host_record_blank, paired_counts, records, round_metric, unjudged_latency)

__all__ = ["FAIL", "INCONCLUSIVE", "LATENCY_KINDS", "MISSING", "NA", "NO_BUDGET", "PAIRED", "PASS", "breached_keys", "calibrate",
           "check", "evaluate", "exit_code", "outcome", "exports_at_hand", "failure_summary", "format_verdicts", "host_class_notes", "host_record_blank",
           "inconclusive_summary", "measure_accuracy", "measure_profile", "merge", "missing_summary",
           "paired_counts", "profile_rule", "records", "round_metric", "stale_records", "unjudged_latency", "write_profile"]
