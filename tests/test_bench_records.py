"""Bench records written before still load: the results files recorded on real hosts
(tests/data/hosts/*/) validate, and every field they hold reads back through BenchRecord as it was
written (#39: the record derives its statistics itself, the file keeps its shape)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from drift_edge.bench.schema import BenchRecord, validate_results

RECORDED = sorted(p for p in (Path(__file__).parent / "data" / "hosts").glob("*/*.json")
                  if "results" in json.loads(p.read_text()))


@pytest.mark.parametrize("path", RECORDED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_recorded_results_still_load_as_written(path):
    doc = json.loads(path.read_text())
    assert validate_results(doc, str(path)) == []
    for r in doc["results"]:
        back = BenchRecord.from_dict(r).to_dict()
        assert {k: back[k] for k in r if k in back} == {k: v for k, v in r.items() if k in back}
        assert BenchRecord.from_dict(back).to_dict() == back
        assert "samples_ms" not in back


def test_check_reads_a_partial_record_by_its_own_key():
    """``report`` judges merged files validated with ``complete=False`` (identity fields only) through
    ``check.evaluate``: such a record reads as a BenchRecord keyed by (arch, runtime, precision, threads)."""
    from drift_edge.check.verdicts import _index, round_metric
    doc = {"schema_version": 1, "host": {}, "results": [
        {"arch": "drift", "runtime": "onnxruntime", "precision": "fp32", "threads": 2, "round_p50_ms": [3.0, 1.0, 2.0]}]}
    assert validate_results(doc, complete=False) == []
    (key, rec), = _index(doc).items()
    assert key == ("drift", "onnxruntime", "fp32", 2) == rec.key and rec.preset is None and rec.batch is None
    assert round_metric(rec, "p50") == 2.0 and round_metric(rec, "best") == 1.0 and round_metric(rec, "p90") is None
