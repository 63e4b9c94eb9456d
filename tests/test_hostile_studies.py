"""Hostile study documents given to ``drift-edge report`` (``--profile-results``, ``--robustness``):
every field the report reads is checked when the document is loaded, so a wrong type, a
non-finite or negative time, an accuracy outside [0, 1] or more entries than any run writes is
one line on stderr and exit 2 before anything is written, never a traceback (exit 3).

The valid documents are built by the writers themselves (``drift_edge.profile.aggregate.summarise``,
``compare``, ``across``, ``effective_peaks``; ``drift_edge.robustness.evaluate_predictions``,
``retention_summary``) from made-up node times and predictions; each case changes one field."""
from __future__ import annotations

import json

import numpy as np
import pytest

from drift_edge.perturb import standard_suite
from drift_edge.profile import schema as profile_schema
from drift_edge.profile.aggregate import summarise
from drift_edge.profile.compare import across, compare
from drift_edge.profile.run import KIND, effective_peaks
from drift_edge.profile.schema import validate_profile
from drift_edge.robustness import schema as rob_mod
from drift_edge.robustness import evaluate_predictions, retention_summary, validate_robustness
from cli_run import run
from builders import one_error_line, results_doc

HOST = {"cpu_model": "test cpu", "hostname": "box", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
        "isa": {"avx2": True}, "machine": "x86_64", "host_class": "avx2", "versions": {}}


# ------------------------------------------------------------------------------- a valid profile
def _node(name, group, kind, ms, precision, macs=None, kernel="Conv"):
    return {"name": name, "op_type": kernel, "path": name, "layer": group, "group": group, "kind": kind,
            "exec_precision": precision, "kernel_name": kernel, "ms": ms, "fused": [], "macs": macs}


def _profile(runtime, precision, scale, note=None):
    """One ``profiles[]`` entry as ``profile_record`` writes it, from made-up node rows: int8 keeps
    one convolution in float and spends time in reorders and quantise nodes."""
    q = precision != "fp32"
    p = "int8" if q else "fp32"
    rows = [_node("norm_raw", "front-end", "other", 0.2 * scale, "fp32", kernel="Sub"),
            _node("enc_x.stem.0", "raw stem", "compute", 2.0 * scale, p, 10**9),
            _node("enc_x.stages.0.0", "raw stage 1", "compute", 1.5 * scale, "fp32" if q else p, 5 * 10**8),
            _node("reorder_1", "raw stage 1", "reorder", 0.4 * scale, p, kernel="Reorder"),
            _node("q_1", "raw stage 1", "qdq", 0.3 * scale, p, kernel="QuantizeLinear"),
            _node("head.0", "head", "compute", 0.1 * scale, p, 10**6, kernel="Gemm")]
    if q:        # a node no layer claims, only in int8: its group's fp32 time is 0, its speed-up 0.0
        rows.append(_node("dq_out", "(unmapped)", "qdq", 0.02, p, kernel="DequantizeLinear"))
    total = sum(r["ms"] for r in rows)
    return {"arch": "drift", "runtime": runtime, "precision": precision, "threads": 1, "tool": "test", "runs": 3,
            "warmup": 1, "sha256": "0" * 64, "artifact": f"{runtime}-{precision}", "execution_precision": None,
            "bench_p50_ms": 1.05 * total, "profiled_run_p50_ms": 1.1 * total, "node_sum_p50_ms": total,
            "node_sum_vs_bench": 1 / 1.05, "profiler_overhead": 0.1 / 1.05, "mapped_share": 1.0,
            "rows": rows, "layers": summarise(rows, "layer"), "groups": summarise(rows, "group"),
            "weights": "trained", "preset": "tiny", "census_check": None, "latency_note": note}


def profile_doc() -> dict:
    """A profile of drift on ONNX Runtime and ExecuTorch (off-target), fp32 and int8-static, as
    ``run_profile`` returns it: two comparisons with a peak analysis and an SQNR, one runtime by
    runtime comparison, a skipped variant."""
    profiles = [_profile("onnxruntime", "fp32", 1.0), _profile("onnxruntime", "int8-static", 0.6),
                _profile("executorch", "fp32", 1.3, "x86 XNNPACK, not the Arm target"),
                _profile("executorch", "int8-static", 0.9, "x86 XNNPACK, not the Arm target")]
    peaks = effective_peaks({"fp32": {"gflops_per_s": 50.0, "kernel": "torch.mm"},
                             "int8": {"gflops_per_s": 150.0, "kernel": "onednn"}}, profiles)
    sqnr = {"layers": {"raw stem": {"sqnr_db": 31.5, "tensor": "t1"}}, "n_matched": 1, "n_samples": 16}
    comparisons = [compare(profiles[0], profiles[1], peaks, sqnr), compare(profiles[2], profiles[3], peaks)]
    return {"schema_version": 1, "kind": KIND, "host": dict(HOST), "created": "2026-01-01T00:00:00+00:00",
            "settings": {"exports": "exports", "preset": "tiny", "archs": ["drift"],
                         "runtimes": ["onnxruntime", "executorch"], "precisions": ["fp32", "int8-static"],
                         "threads": [1], "runs": 3, "warmup": 1, "pin": False, "bench_rule": {}, "sqnr_samples": 16},
            "peaks": {"1": peaks}, "profiles": profiles, "comparisons": comparisons,
            "across": across(profiles, {1: peaks}),
            "sqnr": {"drift/onnxruntime": sqnr, "drift/executorch": {"error": "not measured here", "layers": {}}},
            "skipped": [{"arch": "drift", "runtime": "pt2", "precision": "fp32", "threads": 1, "status": "skipped",
                         "reason": "no per-layer profiler"}],
            "failed": [], "note": "a separate run from bench"}


# ------------------------------------------------------------------------------- a valid robustness study
def robustness_doc() -> dict:
    """``run_robustness``'s document for drift on ONNX Runtime fp32 and int8-static under the
    standard suite, from made-up predictions on 64 samples."""
    suite = standard_suite(["blue", "green", "red", "red_edge", "nir", "panchromatic"])
    rng = np.random.default_rng(0)
    y = rng.integers(0, 3, 64)
    fp32 = [np.where(rng.random(64) < 0.9, y, (y + 1) % 3) for _ in suite]
    int8 = [np.where(rng.random(64) < 0.95, p, (p + 1) % 3) for p in fp32]
    results = evaluate_predictions({("drift", "onnxruntime", "fp32"): fp32,
                                    ("drift", "onnxruntime", "int8-static"): int8}, y, suite)
    return {"schema_version": 1, "preset": "tiny", "data": "synthetic", "weights": "trained",
            "weights_by_arch": {"drift": "trained"}, "accuracy_meaningful": True, "seed": 42, "exports": "exports",
            "perturbations": [p.name for p in suite],
            "perturbation_inputs": [{"name": p.name, "kind": p.kind, "value": p.value, "sha256": "0" * 64}
                                    for p in suite],
            "variants": [], "skipped": [], "results": results, "retention": retention_summary(results)}


INF = "__INF__"        # written as 1e999, which JSON reads as infinity (NaN and Infinity are refused by name)


def write(path, doc):
    path.write_text(json.dumps(doc).replace(f'"{INF}"', "1e999"))
    return path


def report(tmp_path, flag, doc):
    """``drift-edge report`` on a valid bench document and ``doc`` given as ``flag``; its exit code."""
    res = write(tmp_path / "bench.json", results_doc())
    study = write(tmp_path / "study.json", doc)
    return run("report", "--results", res, "--out", tmp_path / "out", "--name", "x", flag, study)


def test_the_writers_documents_are_valid_and_render(tmp_path):
    prof, rob = profile_doc(), robustness_doc()
    assert validate_profile(prof) == [] and validate_robustness(rob) == []
    res = write(tmp_path / "bench.json", results_doc())
    assert run("report", "--results", res, "--out", tmp_path / "out", "--name", "x",
               "--profile-results", write(tmp_path / "p.json", prof),
               "--robustness", write(tmp_path / "r.json", rob)) == 0
    md = (tmp_path / "out" / "x" / "report.md").read_text()
    assert "## Why int8 buys 1.44x-1.65x here" in md and "## Robustness" in md
    assert "Most of the gap:" in md and "Still in float in the int8 model:" in md      # every sentence is read
    assert "| (unmapped) | 0.00 | 0.02 | 0.00x |" in md                                   # fp32 0 ms: speed-up 0
    assert "executorch fp32 takes 1.30x onnxruntime's time" in md and "SQNR of drift/executorch" in md
    assert (tmp_path / "out" / "x" / "profile-layer-groups.png").stat().st_size > 0


def _groups(d, n, distinct=True):
    g = d["comparisons"][0]["groups"][1]
    d["comparisons"][0]["groups"] = [dict(g, group=f"g{j}" if distinct else g["group"]) for j in range(n)]


@pytest.mark.parametrize("change, field", [
    (lambda d: d["comparisons"][0].update(speedup="fast"), "comparisons[0].speedup"),
    (lambda d: d["comparisons"][0].update(speedup=None), "comparisons[0].speedup"),
    (lambda d: d["comparisons"][0].update(fp32_ms=INF), "comparisons[0].fp32_ms"),
    (lambda d: d["comparisons"][0].update(threads=0), "comparisons[0].threads"),
    (lambda d: d["comparisons"][0].update(top_int8=[3]), "comparisons[0].top_int8"),
    (lambda d: d["comparisons"][0].update(peak_int8_gflops_per_s=None), "comparisons[0]: peak_allowed_speedup"),
    (lambda d: d["comparisons"][1].update(peak_sources=["GEMM"]), "comparisons[1].peak_sources"),
    (lambda d: d["comparisons"][1].update(gap_groups=[{"group": "raw stem"}]),
     "comparisons[1].gap_groups[0].excess_ms"),
    (lambda d: d["comparisons"][0]["float_layers"][0].update(layers="enc_x"), "comparisons[0].float_layers[0].layers"),
    (lambda d: d["comparisons"][0]["groups"][1].update(speedup="2x"), "comparisons[0].groups[1].speedup"),
    (lambda d: d["comparisons"][0]["groups"][1].update(int8_kernels=["Conv"]), "comparisons[0].groups[1].int8_kernels"),
    (lambda d: d["comparisons"][0]["groups"][1].update(int8_precisions={"int8": "3"}),
     "comparisons[0].groups[1].int8_precisions"),
    (lambda d: d["comparisons"][0]["groups"][1].update(flags=[1]), "comparisons[0].groups[1].flags"),
    (lambda d: d["comparisons"][0]["groups"][1].update(fp32_ms=-1.0), "comparisons[0].groups[1].fp32_ms"),
    (lambda d: d["comparisons"][0]["groups"][1].update(int8_ms=INF), "comparisons[0].groups[1].int8_ms"),
    (lambda d: d["comparisons"][0]["groups"][1].update(int8_share=1.5), "comparisons[0].groups[1].int8_share"),
    (lambda d: d["comparisons"][0]["groups"][1].pop("sqnr_db"), "comparisons[0].groups[1].sqnr_db"),
    (lambda d: d["profiles"][0].update(weights=["trained"]), "profiles[0].weights"),
    (lambda d: d["host"].update(isa=["avx2"]), "host.isa"),
    (lambda d: d["settings"].update(runs="30"), "settings.runs"),
    (lambda d: d.update(sqnr=["drift/onnxruntime"]), "sqnr"),
    (lambda d: d["sqnr"]["drift/executorch"].update(error=5), "sqnr['drift/executorch'].error"),
    (lambda d: d.update(skipped=[{"arch": "drift"}]), "skipped[0].runtime"),
    (lambda d: d["across"][0]["groups"][0]["ms"].update(onnxruntime="1"), "across[0].groups[0].ms"),
    (lambda d: d["across"][0]["groups"][0]["peak_fraction"].update(tflite=0.5), "across[0].groups[0].peak_fraction"),
    (lambda d: d["across"][0].update(latency_notes=["x86"]), "across[0].latency_notes"),
    (lambda d: d["across"][0]["slower"][0].update(vs_fastest="slow"), "across[0].slower[0].vs_fastest"),
    (lambda d: d["across"][0]["slower"][0].update(bench_p50_ms=None), "across[0].slower[0]: vs_fastest"),
    (lambda d: d["across"][0]["slower"][0]["groups"][0].update(share=2), "across[0].slower[0].groups[0].share"),
    (lambda d: _groups(d, 20_000, distinct=False),
     f"layer-group rows together, more than {profile_schema.MAX_GROUP_ROWS}"),
    (lambda d: _groups(d, profile_schema.MAX_GROUPS + 1), "distinct layer groups"),
    (lambda d: d.update(comparisons=d["comparisons"] * (profile_schema.MAX_COMPARISONS // 2 + 1)), "comparisons has"),
])
def test_report_refuses_a_hostile_profile_in_one_line(tmp_path, capsys, change, field):
    doc = profile_doc()
    change(doc)
    assert report(tmp_path, "--profile-results", doc) == 2
    line = one_error_line(capsys)
    assert field in line and "re-run drift-edge profile" in line
    assert not (tmp_path / "out").exists()


def _drop_clean(d):
    d["results"] = [r for r in d["results"] if r["perturbation"] != "clean"]


def _other_n(d):
    d["results"][5].pop("paired_fp32")
    d["results"][5]["n_samples"] = 63


@pytest.mark.parametrize("change, field", [
    (lambda d: d["results"][0].update(accuracy=1.5), "results[0].accuracy"),
    (lambda d: d["results"][0].update(accuracy=-0.1), "results[0].accuracy"),
    (lambda d: d["results"][0].update(accuracy=INF), "results[0].accuracy"),
    (lambda d: d["results"][0].update(top1_agreement_fp32=2), "results[0].top1_agreement_fp32"),
    (lambda d: d["results"][0].update(n_samples=0), "results[0].n_samples"),
    (lambda d: d["results"][0].update(n_samples=64.0), "results[0].n_samples"),
    (lambda d: d["results"][0].update(perturbation=3), "results[0].perturbation"),
    (lambda d: d["results"][0].update(perturbation="unclean"), "results[0].perturbation 'unclean'"),
    (_drop_clean, "under 'clean'"),
    (lambda d: d["results"].append(dict(d["results"][0])), "repeats"),
    (_other_n, "results[5].n_samples 63"),
    (lambda d: d.update(perturbations="clean"), "perturbations"),
    (lambda d: d["perturbations"].append("clean"), "perturbations"),
    (lambda d: d.update(weights=None), "weights"),
    (lambda d: d.update(accuracy_meaningful="yes"), "accuracy_meaningful"),
    (lambda d: d["retention"][0].update(mean_accuracy_ratio="high"), "retention[0].mean_accuracy_ratio"),
    (lambda d: d["retention"][0].update(min_accuracy_ratio=INF), "retention[0].min_accuracy_ratio"),
    (lambda d: d["retention"][0].update(worst_perturbation=["clean"]), "retention[0].worst_perturbation"),
    (lambda d: d.update(perturbations=[f"p{i}" for i in range(rob_mod.MAX_PERTURBATIONS + 1)]), "perturbations has"),
])
def test_report_refuses_a_hostile_robustness_study_in_one_line(tmp_path, capsys, change, field):
    doc = robustness_doc()
    change(doc)
    assert report(tmp_path, "--robustness", doc) == 2
    line = one_error_line(capsys)
    assert field in line and "re-run drift-edge robustness" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("limit, key", [("MAX_RESULTS", "results"), ("MAX_RETENTION", "retention")])
def test_a_robustness_study_longer_than_any_run_writes_is_refused(tmp_path, capsys, monkeypatch, limit, key):
    doc = robustness_doc()
    monkeypatch.setattr(rob_mod, limit, len(doc[key]) - 1)
    assert report(tmp_path, "--robustness", doc) == 2
    assert f"{key} has {len(doc[key])} rows" in one_error_line(capsys)
    assert not (tmp_path / "out").exists()


def test_a_profile_with_more_node_rows_than_any_profile_is_refused(monkeypatch):
    doc = profile_doc()
    monkeypatch.setattr(profile_schema, "MAX_NODES", len(doc["profiles"][0]["rows"]) - 1)
    assert any(e.startswith("profiles[0].rows has") for e in validate_profile(doc))


def test_the_limits_hold_what_the_writers_write():
    """Each bound is above what a run of the built-in models and sensors writes."""
    from drift_edge.artifacts import MAX_ARTIFACTS
    from drift_edge.bands import SENSORS
    from drift_edge.models import create_model, list_models
    from drift_edge.profile.layers import group_of, layer_of
    groups = set()
    for arch in list_models():
        model = create_model(arch, "tiny")
        groups |= {group_of(layer_of(n)) for n, m in model.named_modules() if n and not list(m.children())}
    assert 4 * (len(groups) + 1) <= profile_schema.MAX_GROUPS          # every group of every model, and unmapped
    suite = max(len(standard_suite(list(s.band_names))) for s in SENSORS.values())
    assert 4 * suite <= rob_mod.MAX_PERTURBATIONS
    assert len(list_models()) * MAX_ARTIFACTS * suite <= rob_mod.MAX_RESULTS
