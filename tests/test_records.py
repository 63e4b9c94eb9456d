"""The artifact record (drift_edge.records): one shape, built in one place, read by attribute.

- every record of a fresh export reads back to the dict the manifest holds (to_dict is the contract);
- a manifest written before the record existed (tests/data/manifests, the export of 60f6aae) still
  loads through drift_edge.artifacts, and its fp32 ``stats`` are read as the record's retention;
- the export builds records in one place: fp32 runs no int8 multiply-add, random-init weights never
  carry an accuracy (also where a producer leaked one), a malformed producer record is a bug (exit 3);
- records are frozen.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from drift_edge import artifacts
from drift_edge.errors import BadInput, InternalError
from drift_edge.records import (RANDOM_SAFE, ArtifactRecord, Retention, record_problems, skipped_artifact)

OLD = Path(__file__).parent / "data" / "manifests"
SHA = "ab" * 32


def _rec(**kw) -> dict:
    return {"path": "model.onnx", "runtime": "onnxruntime", "precision": "fp32", "sha256": SHA, "bytes": 10,
            "status": "ok", **kw}


def _without_none(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


def test_every_record_of_a_fresh_export_reads_back_as_written(tiny_exports):
    n = 0
    for e in artifacts.find_exports(tiny_exports, "tiny"):
        assert len(e.records) == len(e.manifest["artifacts"])
        for rec, raw in zip(e.records, e.manifest["artifacts"]):
            assert rec.to_dict() == raw
            assert json.loads(json.dumps(rec.to_dict())) == raw
            n += 1
    assert n >= 8


def test_a_random_init_export_carries_no_accuracy_anywhere(tiny_exports):
    for e in artifacts.find_exports(tiny_exports, "tiny"):
        assert e.weights == "random-init"
        for rec in e.records:
            r = rec.retention
            assert (r.accuracy, r.f1, r.accuracy_delta) == (None, None, None), rec.key
            assert set(r.stats or {}) <= set(RANDOM_SAFE), rec.key
            assert "stats" not in rec.to_dict()


@pytest.mark.parametrize("name", sorted(p.name for p in OLD.glob("*.json")))
def test_a_manifest_written_before_the_record_still_loads(tmp_path, name):
    """The manifest of a tiny export made by the tree before the record (60f6aae): validated and
    read through drift_edge.artifacts (its files are not here; nothing is verified)."""
    old = json.loads((OLD / name).read_text())
    folder = tmp_path / old["preset"] / old["arch"]
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps(old))
    e = artifacts.open_export(folder)
    assert [r.key for r in e.records] == [(a["runtime"], a["precision"]) for a in old["artifacts"]]
    for rec, raw in zip(e.records, old["artifacts"]):
        assert rec.status == raw.get("status", "ok") and rec.sha256 == raw.get("sha256")
        assert rec.retention.accuracy == raw.get("accuracy")
        stats = raw.get("retention") if raw.get("retention") is not None else raw.get("stats")
        assert rec.retention.stats == stats
        out = rec.to_dict()
        if "stats" in raw and "retention" not in raw:       # fp32 kept its table under "stats"
            assert out["retention"] == raw["stats"] and "stats" not in out
        assert {k: v for k, v in _without_none(out).items() if k != "retention"} == \
            {k: v for k, v in _without_none(raw).items() if k not in ("retention", "stats")}
    assert e.select("onnxruntime", "fp32").path == "model.onnx"


def test_the_old_manifests_are_the_shapes_that_changed():
    """The fixture must hold what it is there to show: an fp32 record with ``stats``."""
    raws = [a for p in OLD.glob("*.json") for a in json.loads(p.read_text())["artifacts"]]
    assert any(a["precision"] == "fp32" and "stats" in a and "retention" not in a for a in raws)
    assert any(a["precision"].startswith("int8") and "retention" in a for a in raws)


def test_from_producer_fills_fp32_mac_share_and_redacts_random_init():
    stats = {"n": 64, "verdict": "ok", "accuracy": 0.9, "top1_agreement": 0.98, "drop_pts": 0.1}
    produced = _rec(accuracy=0.9, f1=0.88, accuracy_delta=0.0, top1_agreement=0.98, stats=stats)
    trained = ArtifactRecord.from_producer(produced, weights="trained")
    assert trained.int8_mac_share == 0.0
    assert trained.retention.stats == stats and trained.retention.verdict == "ok"
    rand = ArtifactRecord.from_producer(produced, weights="random-init")
    assert rand.retention.accuracy is None and rand.retention.accuracy_delta is None
    assert dict(rand.retention.stats) == {"n": 64, "top1_agreement": 0.98}
    assert rand.retention.top1_agreement == 0.98
    # a record with a file that is not fp32 keeps the share it has (None: not measured)
    int8 = ArtifactRecord.from_producer(_rec(precision="int8-static", path="m.int8.onnx"), weights="trained")
    assert int8.int8_mac_share is None


def test_a_producer_leaking_both_tables_is_written_once():
    stats = {"n": 8, "accuracy": 0.5, "top1_agreement": 1.0}
    rec = ArtifactRecord.from_producer(_rec(precision="int8-static", retention=stats, stats=stats),
                                       weights="random-init")
    out = rec.to_dict()
    assert "stats" not in out and out["retention"] == {"n": 8, "top1_agreement": 1.0}


def test_a_malformed_producer_record_is_an_internal_error():
    with pytest.raises(InternalError, match="malformed artifact record.*int8_mac_share"):
        ArtifactRecord.from_producer(_rec(int8_mac_share=1.5), weights="trained")
    with pytest.raises(InternalError, match="sha256"):
        ArtifactRecord.from_producer(_rec(sha256=None), weights="trained")


@pytest.mark.parametrize("field,value,msg", [
    ("runtime", "tflite", "runtime 'tflite'"),
    ("precision", "fp8", "precision 'fp8'"),
    ("status", "great", "status 'great'"),
    ("accuracy", 2.0, "fraction"),
    ("accuracy_delta", "x", "number or null"),
    ("parity", [1, 2], "parity must be an object"),
    ("retention", "ok", "retention must be an object"),
    ("error", 3, "error must be a string"),
    ("path", "../x.onnx", "not a plain relative path"),
    ("companions", {"path": "a"}, "companions must be a list"),
])
def test_record_problems_name_the_field(field, value, msg):
    errs = record_problems(_rec(**{field: value}), "artifacts[0]")
    assert errs and any(msg in e for e in errs), errs
    with pytest.raises(BadInput, match="artifacts\\[0\\]"):
        ArtifactRecord.from_dict(_rec(**{field: value}), "artifacts[0]")


def test_a_manifest_with_a_bad_record_is_refused_by_the_reader(tmp_path):
    m = json.loads(sorted(OLD.glob("*.json"))[0].read_text())
    m["artifacts"][0]["parity"] = "fine"
    folder = tmp_path / m["preset"] / m["arch"]
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BadInput, match=r"artifacts\[0\]\.parity must be an object"):
        artifacts.open_export(folder)


def test_skipped_records_have_no_file_and_say_why():
    rec = ArtifactRecord.skipped("model.xml", "openvino", "bf16", "no bf16 on this host", openvino={"x": 1})
    d = skipped_artifact("model.xml", "openvino", "bf16", "no bf16 on this host", openvino={"x": 1})
    assert rec.to_dict() == d
    assert d["status"] == "skipped" and d["sha256"] is None and d["reason"] == "no bf16 on this host"
    assert not rec.has_file and rec.why_not_ok == "no bf16 on this host" and rec.extra("openvino") == {"x": 1}
    assert record_problems(d, "r") == []


def test_records_are_frozen():
    rec = ArtifactRecord.from_dict(_rec(opset=17, companions=[{"path": "m.bin", "sha256": SHA, "bytes": 5}]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.status = "failed"
    with pytest.raises(TypeError):
        rec.extras["opset"] = 18
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.retention.accuracy = 1.0
    assert rec.total_bytes == 15 and rec.key == ("onnxruntime", "fp32")
    assert isinstance(rec.retention, Retention) and rec.retention.empty


def test_the_tolerance_rule_is_one_function_every_int8_producer_uses():
    """#38: trained weights state the drop they were judged against, random-init ones 'not-applied',
    in every runtime's int8 record (the rule was written four times)."""
    import inspect

    from drift_edge.backends.executorch import int8 as et
    from drift_edge.backends.onnxruntime import variants
    from drift_edge.backends.openvino import build as ov
    from drift_edge.backends.pt2 import int8 as pt2
    from drift_edge.records import NOT_APPLIED, tolerance_field
    assert tolerance_field(True, 1) == {"max_accuracy_drop_pts": 1.0}
    assert tolerance_field(False, 1.0) == NOT_APPLIED == "not-applied"
    for mod in (et, variants, ov, pt2):
        src = inspect.getsource(mod)
        assert "tolerance_field(" in src and '"max_accuracy_drop_pts"' not in src, mod.__name__


def test_random_init_is_redacted_once_in_the_record():
    """#38: the fp32 validation and OpenVINO's variants hand the record what they measured; the
    record (ArtifactRecord.from_producer) is the one place random-init accuracy is taken out."""
    import inspect

    from drift_edge.backends.openvino import build as ov
    from drift_edge.export import pipeline
    from drift_edge.records import RANDOM_SAFE, ArtifactRecord
    stats = {"n": 10, "top1_agreement": 0.9, "kl_mean": 0.01, "logit_cosine": 0.99, "accuracy": 0.5,
             "accuracy_delta": -0.1, "verdict": "ok"}
    d = {"path": "model.xml", "runtime": "openvino", "precision": "bf16", "sha256": "0" * 64, "bytes": 1,
         "status": "ok", "accuracy": 0.5, "f1": 0.4, "accuracy_delta": -0.1, "top1_agreement": 0.9,
         "logit_cosine": 0.99, "int8_mac_share": 0.0, "retention": stats}
    rec = ArtifactRecord.from_producer(d, weights="random-init").to_dict()
    assert rec["accuracy"] is rec["f1"] is rec["accuracy_delta"] is None
    assert rec["top1_agreement"] == 0.9 and set(rec["retention"]) <= set(RANDOM_SAFE)
    assert ArtifactRecord.from_producer(d, weights="trained").to_dict()["accuracy"] == 0.5
    for fn in (pipeline._artifact_accuracy, ov._retention):
        src = inspect.getsource(fn)
        assert "accuracy=None" not in src and "shown_stats" not in src, fn.__name__
