"""The paper's experiments on a dataset: the single band-ratio study (Table II) and the main
protocol (four architectures x seeds 42, 7, 21: Table I and the computational figures).

The architecture x seed loop is written once, :func:`seed_sweep` (``drift-edge paper`` runs it
through :func:`paper_protocol`, ``drift-edge train`` directly); every run goes through
:func:`drift_edge.train.train_model` with the paper's recipe of its architecture. The published
figures sit next to ours, labelled as published (i7-10700, real oil-on-soil data), never mixed
with what was measured here.

One job per module: ``common`` (seeds, statistics), ``sweep`` (the architecture x seed loop),
``table1`` (the main protocol), ``table2`` (the band-ratio study).
"""
from __future__ import annotations

from .common import PAPER_SEEDS, PUBLISHED_LABEL, SCHEMA_VERSION, check_seeds, mean_std
from .sweep import ArchSummary, SeedRun, Sweep, seed_checkpoint_path, seed_sweep, summarize
from .table1 import measure_latency, paper_markdown, paper_protocol
from .table2 import TABLE2_LABEL, TABLE2_PUBLISHED, ratio_experiment, ratio_markdown, table2_pair_order

__all__ = ["PAPER_SEEDS", "PUBLISHED_LABEL", "SCHEMA_VERSION", "TABLE2_LABEL", "TABLE2_PUBLISHED", "ArchSummary",
           "SeedRun", "Sweep", "check_seeds", "mean_std", "measure_latency", "paper_markdown", "paper_protocol", "ratio_experiment", "ratio_markdown", "seed_checkpoint_path",
           "seed_sweep", "summarize", "table2_pair_order"]
