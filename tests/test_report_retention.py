"""The report shows retention with its uncertainty, what int8 buys per preset, which PyTorch
artifact to deploy, and the runtime facts that change a deployment (OpenVINO's execution
precision, ONNX Runtime float convolutions, pt2's compiled thread count, the predict overhead).

Built from the session's random-init tiny exports (copied): one copy relabelled as a trained
``tiny`` export whose int8 records carry retention computed by drift_edge.retention from paired
tables chosen here, plus pt2 records; one copy as a random-init ``edge`` preset. The bench
document's latencies are chosen here too, so every ratio the report prints is known.
"""
import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from drift_edge import retention as R
from drift_edge.bench.discover import CARRIED, carried, discover_variants
from drift_edge.quantize.ladder import shown_stats, tolerance_status
from drift_edge.report import build_report
from drift_edge.report.summary import pytorch_advice
from drift_edge.report.formatting import fmt_ms
from drift_edge.report.variants import MeasuredVariant

TOL = 1.0
# paired tables (fp32 right & variant right, b, c, both wrong) of the trained tiny int8 variants
TABLES = {("drift", "onnxruntime", "int8-static"): (180, 5, 1, 14),      # 2 pts, not significant: inconclusive
          ("drift", "torchscript", "int8-static"): (1900, 10, 5, 85),    # 0.25 pts: ok
          ("drift", "pt2", "int8-static"): (1905, 6, 4, 85),             # 0.10 pts: ok
          ("drift", "openvino", "int8-static"): (1800, 100, 10, 90),     # 4.5 pts, significant: failed tolerance
          ("drift", "openvino", "bf16"): (1990, 0, 0, 10),
          ("raw-only", "onnxruntime", "int8-static"): (1900, 8, 8, 84),
          ("raw-only", "torchscript", "int8-static"): (1900, 9, 7, 84),
          ("raw-only", "openvino", "int8-static"): (1900, 9, 6, 85),
          ("raw-only", "openvino", "bf16"): (1990, 0, 0, 10)}
# p50 at 1 thread (ms); 2 threads is 0.6x
MS = {("torch", "fp32"): 10.0, ("torchscript", "fp32"): 9.0, ("pt2", "fp32"): 7.5, ("onnxruntime", "fp32"): 8.0,
      ("openvino", "fp32"): 7.0, ("openvino", "bf16"): 3.0, ("torchscript", "int8-static"): 2.5,
      ("pt2", "int8-static"): 2.0, ("onnxruntime", "int8-static"): 1.5, ("openvino", "int8-static"): 1.0}
ARCHS = ("raw-only", "drift")


def stats_for(n11, b, c, n00, tolerance_pts=TOL):
    """drift_edge.retention.compare on logits that realise the paired table (two classes)."""
    n = n11 + b + c + n00
    y = np.zeros(n, np.int64)
    ref_right = np.r_[np.ones(n11 + b, bool), np.zeros(c + n00, bool)]
    var_right = np.r_[np.ones(n11, bool), np.zeros(b, bool), np.ones(c, bool), np.zeros(n00, bool)]
    ref = np.where(ref_right[:, None], [[2.0, 0.0]], [[0.0, 2.0]])
    var = np.where(var_right[:, None], [[1.9, 0.1]], [[0.1, 1.9]])
    return R.compare(ref, var, y, 2, tolerance_pts=tolerance_pts).to_dict()


def _file(folder: Path, name: str, payload: bytes) -> dict:
    (folder / name).write_bytes(payload)
    return {"path": name, "sha256": hashlib.sha256(payload).hexdigest(), "bytes": len(payload)}


def as_bf16_host(m: dict) -> None:
    """Give a manifest the OpenVINO bf16 record an AVX512-BF16/AMX host writes (the fp32 IR
    compiled with the bf16 hint), whatever host made the session's exports: a host without bf16
    writes a skipped record instead, which has no file to verify."""
    arts = m["artifacts"]
    fp32 = next(a for a in arts if (a["runtime"], a["precision"]) == ("openvino", "fp32"))
    bf16 = {**json.loads(json.dumps(fp32)), "precision": "bf16"}
    m["artifacts"] = [bf16 if (a["runtime"], a["precision"]) == ("openvino", "bf16") else a for a in arts]
    if bf16 not in m["artifacts"]:
        m["artifacts"].append(bf16)
    for a in m["artifacts"]:      # and the float parts of its NNCF int8 IR run in bf16 there
        if (a["runtime"], a["precision"]) == ("openvino", "int8-static"):
            a["int8_float_precision"] = "bf16"


def _trained_tiny(src: Path, dst: Path, arch: str) -> None:
    shutil.copytree(src, dst)
    mp = dst / "manifest.json"
    m = json.loads(mp.read_text())
    as_bf16_host(m)
    m["weights"] = "trained"
    m["eval"] = {"accuracy": 0.95}
    for a in m["artifacts"]:
        a["weights"] = "trained"
        if a["precision"] == "fp32":      # fp32 parity on the same samples: the same right/wrong
            a["stats"] = stats_for(1900, 0, 0, 100, tolerance_pts=None)
            a["accuracy"], a["accuracy_delta"] = 0.95, 0.0
        cells = TABLES.get((arch, a["runtime"], a["precision"]))
        if cells is None:
            continue
        st = stats_for(*cells)
        a["retention"] = shown_stats(st, True)
        a["accuracy"], a["accuracy_delta"] = st["accuracy"], st["accuracy_delta"]
        a["status"], failure = tolerance_status(st, TOL)
        if failure:
            a["failure"] = failure
        if a["runtime"] == "onnxruntime" and arch == "raw-only":
            a["ort_optimized_census"]["float_conv_unexpected"] = 3
    if arch == "drift":      # pt2 packages (their bytes are not loaded by the report, only verified)
        for prec in ("fp32", "int8-static"):
            rec = _file(dst, f"model.{prec}.pt2", f"pt2 {prec} package".encode())
            rec.update(runtime="pt2", precision=prec, status="ok", compile_s=12.5, compiled_for_threads=1,
                       cpu_isa="AVX512 AVX512_VNNI AMX_TILE", weights="trained")
            if prec != "fp32":
                st = stats_for(*TABLES[(arch, "pt2", prec)])
                rec.update(retention=st, accuracy=st["accuracy"], accuracy_delta=st["accuracy_delta"],
                           status=tolerance_status(st, TOL)[0])
            m["artifacts"].append(rec)
    mp.write_text(json.dumps(m))


def _edge(src: Path, dst: Path) -> None:
    shutil.copytree(src, dst)
    mp = dst / "manifest.json"
    m = json.loads(mp.read_text())
    m["preset"] = "edge"
    mp.write_text(json.dumps(m))


def _records(exports: Path, preset: str, arch: str, weights: str) -> list[dict]:
    man = json.loads((exports / preset / arch / "manifest.json").read_text())
    arts = {(a["runtime"], a["precision"]): a for a in man["artifacts"]}
    out = []
    for (rt, pr), base in MS.items():
        a = arts.get((rt, pr))
        if rt != "torch" and a is None:
            continue
        for t in (1, 2):
            p50 = round(base * (1.0 if t == 1 else 0.6), 4)
            ex = {"openvino": {"fp32": "bf16", "bf16": "bf16", "int8-static": "int8"}}.get(rt, {}).get(pr, pr)
            out.append({"arch": arch, "preset": preset, "runtime": rt, "precision": pr, "threads": t, "batch": 1,
                        "p50_ms": p50, "p90_ms": round(1.1 * p50, 4), "bare_p50_ms": round(p50 - 0.1, 4),
                        "overhead_ms": 0.1, "n_runs": 50, "cv": 0.02, "noisy": False, "oversubscribed": False,
                        "status": (a or {}).get("status", "ok"), "weights": weights, "execution_precision": ex,
                        "artifact": str(exports / preset / arch / a["path"]) if a else None,
                        "retention": (a or {}).get("retention"), "peak_rss_mb": 100.0})
    return out


@pytest.fixture(scope="module")
def setup(tiny_exports, tmp_path_factory):
    root = tmp_path_factory.mktemp("report-retention")
    exports = root / "exports"
    for arch in ARCHS:
        _trained_tiny(tiny_exports / "tiny" / arch, exports / "tiny" / arch, arch)
    _edge(tiny_exports / "tiny" / "drift", exports / "edge" / "drift")
    results = [r for arch in ARCHS for r in _records(exports, "tiny", arch, "trained")]
    results += _records(exports, "edge", "drift", "random-init")
    host = {"hostname": "box", "cpu_model": "Test CPU", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
            "isa": {"avx2": True}, "versions": {}, "loadavg_before": [0, 0, 0], "loadavg_after": [0, 0, 0],
            "gemm_gflops": {"1": 50.0, "2": 95.0}}
    doc = {"schema_version": 1, "host": host, "settings": {"mode": "quick"}, "results": results}
    path = root / "bench.json"
    path.write_text(json.dumps(doc))
    out = build_report([path], exports, root / "reports", "mixed",
                       profiles=[{"profile": "roomy", "latency_budget_ms": 100.0, "accuracy_tolerance_pts": 50.0,
                                  "preset": "tiny", "arch": "drift", "threads": [1]}])
    md = (out / "report.md").read_text()
    return {"exports": exports, "doc": doc, "dir": out, "md": md,
            "merged": json.loads((out / "results.json").read_text())}


def _row(md: str, *starts: str) -> str:
    return next(line for line in md.splitlines() if all(s in line for s in starts))


def _section(md: str, title: str) -> str:
    return md.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_discover_carries_retention_into_bench_variants(setup):
    assert "retention" in CARRIED
    vs, _ = discover_variants(setup["exports"], "tiny", ["drift"], ["onnxruntime"], ["int8-static"])
    man = json.loads((setup["exports"] / "tiny" / "drift" / "manifest.json").read_text())
    rec = next(a for a in man["artifacts"] if (a["runtime"], a["precision"]) == ("onnxruntime", "int8-static"))
    (v,) = vs
    assert carried(v)["retention"] == rec["retention"] and carried(v)["retention"]["b"] == 5
    # what the export writes (drift_edge.retention.compare(...).to_dict()) passes the results schema
    from drift_edge.bench.schema import validate_results
    doc = {**setup["doc"], "results": [{**r, "retention": rec["retention"]} for r in setup["doc"]["results"][:3]]}
    assert validate_results(doc, complete=False) == []


def test_first_screen_is_what_int8_buys_per_preset_with_per_preset_weights(setup):
    md = setup["md"]
    first = md.split("\n## ", 1)[1].splitlines()[0]
    assert first == "What int8 buys"
    banner = next(line for line in md.splitlines() if "RANDOM-INIT WEIGHTS" in line)
    assert "preset edge (drift)" in banner and "Trained weights: preset tiny" in banner
    sec = _section(md, "What int8 buys")
    assert "**What int8 buys: preset edge — LATENCY ONLY (random-init weights)**" in sec
    assert "**What int8 buys: preset tiny — trained weights**" in sec
    rows = {(r["preset"], r["arch"], r["threads"]): r for r in setup["merged"]["int8_summary"]}
    # tiny drift: ONNX Runtime int8 (1.5 ms) is inconclusive and OpenVINO int8 (1.0 ms) failed its tolerance,
    # so the fastest deployable int8 is pt2 int8 (2.0 ms), against pt2 fp32 (7.5) and ORT fp32 (8.0)
    r = rows[("tiny", "drift", 1)]
    assert (r["runtime"], r["precision"]) == ("pt2", "int8-static")
    assert r["vs_own_fp32"] == pytest.approx(7.5 / 2.0) and r["vs_ort_fp32"] == pytest.approx(8.0 / 2.0)
    assert [p["status"] for p in r["passed_over"]] == ["failed-tolerance", "inconclusive"]
    row = _row(sec, "| drift | 1 | PyTorch AOTInductor (.pt2) int8-static |")
    assert "3.75x" in row and "4.00x" in row and "+0.10 pts [" in row
    assert "ONNX Runtime int8-static 1.50 ms: inconclusive" in row and "n ≈ 1,180 would decide" in row
    # edge (random-init): the fastest int8 wins on latency alone, and says so
    e = rows[("edge", "drift", 2)]
    assert (e["runtime"], e["precision"]) == ("openvino", "int8-static") and e["random_init"]
    assert e["vs_ort_fp32"] == pytest.approx(8.0 / 1.0)
    assert "latency only (random-init weights)" in _row(sec, "| drift | 2 | OpenVINO int8-static |")


def test_accuracy_retention_section_has_intervals_counts_and_verdicts(setup):
    sec = _section(setup["md"], "Accuracy retention")
    st = stats_for(*TABLES[("drift", "onnxruntime", "int8-static")])
    row = _row(sec, "| drift | ONNX Runtime | int8-static |")
    lo, hi = R.wilson_interval(181, 200)
    assert f"| 200 | {100 * 181 / 200:.2f} % [{100 * lo:.2f}, {100 * hi:.2f}] | 92.50 % |" in row
    dlo, dhi = st["drop_ci_pts"]
    assert f"+2.00 pts [{dlo:+.2f}, {dhi:+.2f}]" in row and "| 5 / 1 |" in row
    assert f"| {R.mcnemar_exact(5, 1):.3g} |" in row
    assert f"inconclusive at 1 pts (n ≈ {st['n_to_decide']:,} would decide)" in row
    ov = _row(sec, "| drift | OpenVINO | int8-static |")
    assert "failed tolerance at 1 pts" in ov and "| 100 / 10 | &lt;0.001 |" in ov      # "<", shown as text
    # OpenVINO bf16 shares model.xml with fp32: its own record (n = 2000, its own table) is the one shown
    assert "| drift | OpenVINO | bf16 | 2000 | 99.50 % [" in sec
    assert _row(sec, "| drift | TorchScript | int8-static |").endswith("| ok at 1 pts |")
    # the random-init preset: agreement, KL and cosine only, labelled
    assert "**Accuracy retention: preset edge — RANDOM-INIT: AGREEMENT WITH FP32 ONLY" in sec
    edge = sec.split("preset edge", 1)[1]
    assert "McNemar" not in edge.split("_", 1)[0] and "top-1 agreement" in edge


def test_per_architecture_tables_show_retention_execution_precision_and_warnings(setup):
    md = setup["md"]
    res = _section(md, "Results per architecture")
    t = res.split("**drift (tiny)**", 1)[1].split("**", 1)[0]
    ort = _row(t, "| ONNX Runtime | int8-static |")
    assert "| inconclusive" in ort and "n ≈ 1,180 would decide" in ort and "McNemar p=0.219" in ort
    assert "| 0.100 ms (11 %) @2t |" in ort                 # predict overhead at the fastest thread count
    ov = _row(t, "| OpenVINO | fp32 |")
    assert "| fp32 | bf16 |" in ov and "labelled fp32, executes bf16" in ov   # never called fp32
    assert "| int8 (float parts bf16) |" in _row(t, "| OpenVINO | int8-static |")
    warn = res.split("**Deployment warnings**", 1)[1].split("\n\n_", 1)[0]
    assert "| raw-only | ONNX Runtime int8-static | 3 convolution(s) stay float" in warn
    assert "| drift | OpenVINO fp32 | labelled fp32, executes bf16 |" in warn
    assert "| drift | PyTorch AOTInductor (.pt2) fp32 | compiled for 1 thread(s), measured at 2" in warn
    assert "pt2 compiled for 1t" in _row(_section(md, "Which PyTorch artifact to deploy"),
                                         "| drift | fp32 | 2 |")


def test_recommendation_skips_inconclusive_and_failed_and_says_why_and_what_it_buys(setup):
    (rec,) = setup["merged"]["recommendations"]
    ch = rec["choice"]
    # OpenVINO int8 (1.0 ms, failed tolerance) and ONNX Runtime int8 (1.5 ms, inconclusive) are faster, never chosen
    assert (ch["runtime"], ch["precision"], ch["threads"]) == ("pt2", "int8-static", 1) and rec["meets"]
    assert not rec["latency_only"]
    assert rec["speedup_vs_ort_fp32"] == pytest.approx(4.0) and rec["speedup_vs_eager"] == pytest.approx(5.0)
    assert ("not recommended although faster: drift OpenVINO int8-static @1t at 1.00 ms (failed tolerance"
            in rec["reason"])
    assert "drift ONNX Runtime int8-static @1t at 1.50 ms (inconclusive" in rec["reason"]
    bullet = _row(setup["md"], "- roomy (drift threads 1) on Test CPU (avx2, 2 cores): ")
    assert "Speed: 4.00x ONNX Runtime fp32 and 5.00x PyTorch eager fp32" in bullet
    assert "Keeps: drop +0.10 pts [" in bullet


def test_pytorch_artifact_paragraph_is_computed_from_the_run(setup):
    sec = _section(setup["md"], "Which PyTorch artifact to deploy")
    tiny = [d for d in setup["merged"]["pytorch_artifact"] if d["preset"] == "tiny"][0]
    by = {d["precision"]: d for d in tiny["decisions"]}
    assert by["fp32"]["choice"] == "pt2" and by["fp32"]["pt2_speedup_geomean"] == pytest.approx(9.0 / 7.5)
    assert by["int8-static"]["choice"] == "pt2" and by["int8-static"]["pt2_speedup_geomean"] == pytest.approx(1.25)
    assert "fp32: deploy pt2 — pt2 runs at 1.20x TorchScript's speed" in sec and "deprecated in torch 2.13" in sec
    assert "compiled for ISA AVX512 AVX512_VNNI AMX_TILE, for 1 thread(s), compile 12 s per package" in sec
    edge = [d for d in setup["merged"]["pytorch_artifact"] if d["preset"] == "edge"][0]
    assert not edge["pt2_exported"]
    assert "preset edge: pt2 was not exported" in sec and "--formats torchscript,onnx,openvino,pt2" in sec


def V(runtime, precision, p50, status="ok", arch="drift", weights="trained", **kw):
    return MeasuredVariant(host="h", preset="tiny", arch=arch, runtime=runtime, precision=precision, status=status,
                   weights=weights, by_threads={1: {"p50_ms": p50, "status": "ok"}}, **kw)


def _int8_decision(ts: MeasuredVariant, pt: MeasuredVariant) -> dict:
    (entry,) = pytorch_advice([V("torch", "fp32", 20.0), ts, pt])[1]
    (d,) = entry["decisions"]
    return d


def test_pytorch_choice_torchscript_when_clearly_faster_and_pt2_when_ts_is_not_ok():
    ts = V("torchscript", "int8-static", 8.7)
    d = _int8_decision(ts, V("pt2", "int8-static", 9.4))          # DESIGN.md's edge DRIFT at 1 thread
    assert d["choice"] == "pt2" and d["pt2_speedup_geomean"] == pytest.approx(8.7 / 9.4)   # within 10 %: pt2
    d = _int8_decision(ts, V("pt2", "int8-static", 12.0))
    assert d["choice"] == "torchscript" and "deploy TorchScript for now — it is 1.38x faster" in d["text"]
    inc = V("torchscript", "int8-static", 5.0, status="inconclusive",
            retention={"n": 200, "both_right": 180, "b": 5, "c": 1, "both_wrong": 14, "drop_pts": 2.0,
                       "drop_ci_pts": [-0.8, 5.2], "mcnemar_p": 0.22, "n_to_decide": 1180, "tolerance_pts": 1.0})
    d = _int8_decision(inc, V("pt2", "int8-static", 12.0))       # slower, but TorchScript may not deploy
    assert d["choice"] == "pt2"
    assert "TorchScript is not ok (drift inconclusive: drop +2.00 pts [-0.80, +5.20]" in d["text"]
    assert "n ≈ 1,180 would decide" in d["text"]
    d = _int8_decision(inc, V("pt2", "int8-static", 12.0, status="failed-tolerance"))
    assert d["choice"] is None and "neither is deployable" in d["text"]
    sec, data = pytorch_advice([V("torchscript", "fp32", 3.0), V("torch", "fp32", 4.0)])
    assert not data[0]["pt2_exported"] and "--preset tiny --formats torchscript,onnx,openvino,pt2" in sec.bullets[0]


def test_report_json_is_finite_and_records_the_summaries(setup):
    merged = setup["merged"]
    assert {"int8_summary", "pytorch_artifact", "recommendations"} <= set(merged)

    def finite(x):
        if isinstance(x, float):
            assert math.isfinite(x)
        elif isinstance(x, dict):
            [finite(v) for v in x.values()]
        elif isinstance(x, list):
            [finite(v) for v in x]
    finite(merged["int8_summary"])
    finite(merged["pytorch_artifact"])
    html = (setup["dir"] / "index.html").read_text()
    assert html.index("What int8 buys") < html.index("Recommendation") < html.index("Accuracy retention")
    assert fmt_ms(2.0) in html


def test_a_variant_the_host_cannot_run_is_reported_skipped_with_its_reason_not_failed(tiny_exports, tmp_path):
    """What a host without AVX512-BF16/AMX writes for OpenVINO bf16 (constructed, so this runs on
    every host): the report's first screen says skipped and why, and does not count it as failed."""
    from drift_edge.records import skipped_artifact
    exports = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", exports / "tiny" / "raw-only")
    mp = exports / "tiny" / "raw-only" / "manifest.json"
    m = json.loads(mp.read_text())
    reason = "this CPU has neither AVX512-BF16 nor AMX-bf16"
    m["artifacts"] = [a for a in m["artifacts"] if (a["runtime"], a["precision"]) != ("openvino", "bf16")]
    m["artifacts"].append(skipped_artifact("model.xml", "openvino", "bf16", reason))
    mp.write_text(json.dumps(m))
    results = [r for r in _records(exports, "tiny", "raw-only", "random-init") if r["precision"] != "bf16"]
    host = {"hostname": "box", "cpu_model": "Test CPU", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
            "isa": {"avx2": True}, "versions": {}, "loadavg_before": [0, 0, 0], "loadavg_after": [0, 0, 0]}
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"schema_version": 1, "host": host, "settings": {"mode": "quick"}, "results": results}))
    out = build_report([path], exports, tmp_path / "reports", "skip")
    head = (out / "report.md").read_text().split("\n## ", 1)[0]
    skipped = next(line for line in head.splitlines() if "Skipped, not failed" in line)
    assert "OpenVINO bf16 skipped for 1 variant (tiny: raw-only)" in skipped and reason in skipped
    assert not any("variant(s) failed" in line for line in head.splitlines())


def test_measurements_of_files_the_export_no_longer_holds_are_flagged_on_the_first_screen(tiny_exports, tmp_path):
    exports = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", exports / "tiny" / "raw-only")
    results = _records(exports, "tiny", "raw-only", "random-init")
    for r in results:
        if (r["runtime"], r["precision"]) == ("onnxruntime", "int8-static"):
            r["sha256"] = "f" * 64
    host = {"hostname": "box", "cpu_model": "Test CPU", "cores_logical": 2, "cores_physical": 2, "cores_usable": 2,
            "isa": {"avx2": True}, "versions": {}, "loadavg_before": [0, 0, 0], "loadavg_after": [0, 0, 0]}
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"schema_version": 1, "host": host, "settings": {"mode": "quick"}, "results": results}))
    head = (build_report([path], exports, tmp_path / "reports", "stale") / "report.md").read_text().split("\n## ", 1)[0]
    line = next(x for x in head.splitlines() if "no longer holds" in x)
    assert "raw-only onnxruntime:int8-static" in line


def test_a_run_that_measured_an_int8_model_at_30_percent_never_recommends_it_on_its_claim(setup, tmp_path):
    """The same bench results and manifests as ``setup``, plus the run's robustness measurement of
    pt2 int8 (the variant ``setup`` recommends on its manifest's claim): measured at 30 % on clean
    held-out inputs, 60 points below its runtime's fp32 on the same samples."""
    rob = {"schema_version": 1, "preset": "tiny", "data": "synthetic", "weights": "trained", "perturbations": ["clean"],
           "results": [{"arch": "drift", "runtime": "pt2", "precision": "int8-static", "perturbation": "clean",
                        "kind": "none", "value": 0, "accuracy": 0.30, "top1_agreement_fp32": 0.35, "n_samples": 1000,
                        "paired_fp32": {"both_right": 300, "b": 600, "c": 0, "both_wrong": 100}}],
           "retention": []}
    path = tmp_path / "robustness.json"
    path.write_text(json.dumps(rob))
    out = build_report([setup["dir"].parent.parent / "bench.json"], setup["exports"], tmp_path / "reports", "measured",
                       profiles=[{"profile": "roomy", "latency_budget_ms": 100.0, "accuracy_tolerance_pts": 50.0,
                                  "preset": "tiny", "arch": "drift", "threads": [1]}], robustness=path)
    merged = json.loads((out / "results.json").read_text())
    (rec,) = merged["recommendations"]
    assert (rec["choice"]["runtime"], rec["choice"]["precision"]) != ("pt2", "int8-static")
    assert "PyTorch AOTInductor (.pt2) int8-static @1t at 2.00 ms (contradicted" in rec["reason"]
    md = (out / "report.md").read_text()
    assert "this run measured 30.00 %" in md and "measured in this run (deploy session" in md
