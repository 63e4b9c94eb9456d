"""The report's "On the Arm target" with ``drift-edge-deploy crosscheck`` results: a table of what
the x86-exported ONNX artifacts did on another CPU's kernels, shown also where the exports hold
ONNX artifacts only, never a time of an emulated host, and a malformed results file refused in
one line before anything is written."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cli_run import run
from drift_edge.crosscheck import validate_results
from drift_edge.report import build_report
from drift_edge.retention import compare
from builders import bench_for, with_pte


def _retention(drop: int, n: int = 400) -> dict:
    """A real ``compare(...).to_dict()`` of ``n`` samples where the variant loses ``drop`` more."""
    y = np.zeros(n, np.int64)
    ref = np.tile(np.array([[2.0, 0.0]], np.float32), (n, 1))
    var = ref.copy()
    var[:drop] = [[0.0, 2.0]]
    return compare(ref, var, y, 2, tolerance_pts=1.0).to_dict()


def crosscheck_doc(exports, *, emulated=False, passed=True, arch="drift") -> dict:
    """A crosscheck results document for the ONNX Runtime artifacts of ``exports/tiny/<arch>``,
    as ``drift-edge-deploy crosscheck`` writes it (validated)."""
    man = json.loads((exports / "tiny" / arch / "manifest.json").read_text())
    rows = []
    for a in man["artifacts"]:
        if a["runtime"] != "onnxruntime" or not a.get("sha256"):
            continue
        row = {"preset": "tiny", "arch": arch, "path": a["path"], "runtime": "onnxruntime", "precision": a["precision"],
               "status": a["status"], "sha256": a["sha256"], "parity": None, "agreement": None,
               "retention_target": None, "retention_reference_host": None, "eval_seconds": 12.5,
               "timing_note": "emulated (qemu-user): not a latency" if emulated else "wall time, not a latency"}
        if a["precision"] == "fp32":
            row.update(n=32, parity={"n": 32, "max_abs_diff": 3e-6, "top1_agreement": 1.0, "atol": 1e-4,
                                     "passed": True})
        else:
            row.update(n=400, agreement={"n": 400, "top1_agreement": 0.9975, "n_differ": 1, "max_abs_diff": 0.02,
                                         "min_top1_agreement": 0.99, "passed": True},
                       retention_target=_retention(2), retention_reference_host=_retention(1))
        rows.append(row)
    host = {"cpu_model": "ARM Cortex-A76", "machine": "aarch64", "host_class": "neon_dotprod", "cores_usable": 4,
            "emulated": emulated, **({"emulator": "qemu-user"} if emulated else {})}
    doc = {"schema_version": 1, "kind": "drift-edge crosscheck", "host": host,
           "reference": {"host": {"cpu_model": "Intel Xeon", "host_class": "avx512_vnni"}, "sha256": "0" * 64,
                         "tolerance_pts": 1.0},
           "rows": rows, "seconds": 60.0, "passed": passed,
           "failures": [] if passed else ["tiny/drift onnxruntime:int8-static: top-1 agrees with x86's int8 on 97 %"]}
    assert validate_results(doc) == []
    return doc


def _report(exports, tmp_path, doc, name="xc") -> str:
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(exports)))
    xc = tmp_path / "crosscheck.json"
    xc.write_text(json.dumps(doc))
    d = build_report([bench], exports, tmp_path / "reports", name, crosscheck=xc)
    return (d / "report.md").read_text()


def _arm_section(md: str) -> str:
    s = md[md.index("## On the Arm target"):]
    return s[:s.index("\n## ", 4)]


def test_onnx_only_exports_with_crosscheck_results_get_the_section_and_its_table(tiny_exports, tmp_path):
    sec = _arm_section(_report(tiny_exports, tmp_path, crosscheck_doc(tiny_exports)))
    assert "**Checked on this CPU's kernels**" in sec and "Artifacts to copy" not in sec    # no .pte here
    assert "| ARM Cortex-A76 (neon_dotprod) | tiny/drift | model.int8-static.onnx | int8-static |" in sec
    assert "int8 top-1 99.75 % (1 of 400 differ)" in sec and "fp32 max \\|Δ\\| 3.00e-06 on 32" in sec
    assert "+0.50 pts [" in sec and ", ok, n=400 | +0.25 pts [" in sec              # target beside x86
    assert "`pip install drift-edge-runtime` (numpy + onnxruntime; docs/deploy.md), then " \
           "`drift-edge-deploy crosscheck" in sec
    assert "made on Intel Xeon (avx512_vnni)" in sec


def test_onnx_only_exports_without_crosscheck_results_have_no_arm_section(tiny_exports, tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    d = build_report([bench], tiny_exports, tmp_path / "reports", "x86", crosscheck=tmp_path / "absent.json")
    assert "On the Arm target" not in (d / "report.md").read_text()


def test_emulated_rows_say_correctness_only_and_show_no_time(tiny_exports, tmp_path):
    sec = _arm_section(_report(tiny_exports, tmp_path, crosscheck_doc(tiny_exports, emulated=True)))
    assert "| ARM Cortex-A76 (neon_dotprod); emulated (qemu-user): correctness only |" in sec
    assert "This host was emulated (qemu-user)" in sec
    assert " ms" not in sec and "12.5" not in sec and "latency" not in sec.split("**Checked on")[1]


def test_a_failed_crosscheck_is_named_and_its_rows_marked(tiny_exports, tmp_path):
    doc = crosscheck_doc(tiny_exports, passed=False)
    row = next(r for r in doc["rows"] if r["agreement"])
    row["agreement"].update(top1_agreement=0.97, n_differ=12, passed=False)
    sec = _arm_section(_report(tiny_exports, tmp_path, doc))
    assert "- crosscheck FAILED: tiny/drift onnxruntime:int8-static: top-1 agrees" in sec
    assert "| FAILED |" in sec


def test_a_row_of_an_artifact_exported_again_since_is_marked_stale(tiny_exports, tmp_path):
    doc = crosscheck_doc(tiny_exports)
    doc["rows"][0]["sha256"] = "f" * 64
    sec = _arm_section(_report(tiny_exports, tmp_path, doc))
    assert "ok (stale: exported again since)" in sec


def test_pte_and_crosscheck_tables_stand_together(tiny_exports, tmp_path):
    exports = with_pte(tiny_exports, tmp_path)
    sec = _arm_section(_report(exports, tmp_path, crosscheck_doc(exports)))
    assert "**Artifacts to copy**" in sec and "**Checked on this CPU's kernels**" in sec
    assert "--runtime executorch" in sec and "drift-edge-runtime" in sec
    assert "| -0.25 pts |" in sec                  # the manifest's accuracy_delta -0.0025, in points


def test_the_report_command_reads_the_default_crosscheck_file(tiny_exports, tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "latest-crosscheck.json").write_text(json.dumps(crosscheck_doc(tiny_exports)))
    assert run("report", "--results", bench, "--exports", tiny_exports, "--name", "dflt") == 0
    md = (tmp_path / "reports" / "dflt" / "report.md").read_text()
    assert "**Checked on this CPU's kernels**" in md
    merged = json.loads((tmp_path / "reports" / "dflt" / "results.json").read_text())
    assert merged["crosscheck"]["source"] == "reports/latest-crosscheck.json" and merged["crosscheck"]["rows"]


def _set(path, value):
    def change(doc):
        *head, last = path
        target = doc
        for k in head:
            target = target[k]
        target[last] = value
    return change


@pytest.mark.parametrize("change,needle", [
    (_set(["kind"], "drift-edge bench"), "not a drift-edge crosscheck"),
    (_set(["schema_version"], "1"), "schema_version"),
    (_set(["rows"], "all"), "rows must be a list"),
    (_set(["rows", 0], 7), "rows[0] must be an object"),
    (_set(["rows", 0, "parity", "max_abs_diff"], "tiny"), "rows[0].parity"),
    (_set(["rows", 1, "agreement", "top1_agreement"], [1]), "rows[1].agreement"),
    (_set(["rows", 1, "retention_target", "drop_ci_pts"], [1.0]), "rows[1].retention_target.drop_ci_pts"),
    (_set(["rows", 1, "retention_reference_host", "n"], True), "rows[1].retention_reference_host.n"),
    (_set(["rows", 1, "retention_target"], None), "rows[1].retention_target must be given"),
    (_set(["rows", 0, "preset"], None), "rows[0].preset"),
    (_set(["host", "emulated"], "yes"), "host.emulated"),
    (_set(["host", "cpu_model"], {"x": 1}), "host.cpu_model"),
    (_set(["reference", "host"], {"cpu_model": 5}), "reference.host"),
    (_set(["reference"], []), "reference must be an object"),
    (_set(["passed"], "true"), "passed must be"),
    (_set(["failures"], [1]), "failures must be"),
])
def test_a_hostile_crosscheck_file_is_refused_in_one_line_and_nothing_is_written(tiny_exports, tmp_path, capsys,
                                                                                  change, needle):
    doc = crosscheck_doc(tiny_exports)
    change(doc)
    bench, xc = tmp_path / "bench.json", tmp_path / "bad.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    xc.write_text(json.dumps(doc))
    assert run("report", "--results", bench, "--exports", tiny_exports, "--out", tmp_path / "reports", "--name", "r",
               "--crosscheck", xc) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "reports" / "r").exists()


@pytest.mark.parametrize("text", ["{not json", '{"kind": "drift-edge crosscheck", "rows": [NaN]}', "[]"])
def test_a_crosscheck_file_that_is_not_one_is_refused(tiny_exports, tmp_path, capsys, text):
    bench, xc = tmp_path / "bench.json", tmp_path / "bad.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    xc.write_text(text)
    assert run("report", "--results", bench, "--exports", tiny_exports, "--out", tmp_path / "reports", "--name", "r",
               "--crosscheck", xc) == 2
    assert "crosscheck results" in capsys.readouterr().err
