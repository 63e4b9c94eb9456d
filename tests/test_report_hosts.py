"""How the report (and the console) name a host, how skipped variants are told, and what
``drift-edge run`` does with library noise on stderr (#35).

The host fixtures are trimmed from recorded runs of the landed project: an Ice Lake Xeon
(AVX-512 VNNI, results with ``host_class``) and an AMD EPYC (AVX2, results of a version that did
not record ``host_class``). Both machines called themselves ``vm``."""
from __future__ import annotations

import json
import logging
import re
import shutil
import warnings
from pathlib import Path

import pytest

from drift_edge.console import host_label, skipped_lines
from drift_edge.report import build_report
from drift_edge.warninglines import KNOWN_NOISE, LibraryNoise, known_noise

DATA = Path(__file__).parent / "data" / "report-hosts"
ICELAKE, EPYC = DATA / "icelake-avx512vnni.json", DATA / "epyc-avx2.json"
ICELAKE_NAME, EPYC_NAME = "Intel Xeon @ 2.60GHz (avx512_vnni, 2 cores)", "AMD EPYC (avx2, 2 cores)"


def _first_screen(md: str) -> str:
    """The title, subtitle and banners: everything before the first section."""
    return md.split("\n## ", 1)[0]


@pytest.fixture(scope="module")
def two_hosts(tmp_path_factory):
    out = build_report([ICELAKE, EPYC], None, tmp_path_factory.mktemp("reports"), "two-hosts")
    return {"md": (out / "report.md").read_text(), "html": (out / "index.html").read_text(),
            "merged": json.loads((out / "results.json").read_text())}


def test_host_label_names_cpu_model_host_class_and_cores_never_the_hostname():
    for path, name in ((ICELAKE, ICELAKE_NAME), (EPYC, EPYC_NAME)):
        host = json.loads(path.read_text())["host"]
        assert host["hostname"] == "vm"
        assert host_label(host) == name
    assert "host_class" not in json.loads(EPYC.read_text())["host"]      # older results: class from the ISA flags


def test_every_host_the_report_names_is_named_by_cpu_model_and_class(two_hosts):
    md, html, merged = two_hosts["md"], two_hosts["html"], two_hosts["merged"]
    assert set(merged["hosts"]) == {ICELAKE_NAME, EPYC_NAME}
    assert {r["host"] for r in merged["results"]} == {ICELAKE_NAME, EPYC_NAME}
    head = _first_screen(md)
    assert ICELAKE_NAME in head and EPYC_NAME in head
    for doc in (md, html):
        assert not re.search(r"\bvm(-\d+)?\b(?![^<]*base64)", doc.split("data:image")[0]), "hostname used as a name"
    # tables: the per-architecture titles and the host table's first column
    for arch in ("raw-only", "drift"):
        for name in (ICELAKE_NAME, EPYC_NAME):
            assert f"**{arch} (tiny) on {name}**" in md
            assert f"{arch} (tiny) on {name}" in html
    host_rows = [line for line in md.splitlines() if line.startswith(("| Intel Xeon", "| AMD EPYC"))]
    assert any(line.startswith(f"| {ICELAKE_NAME} | Intel(R) Xeon(R)") for line in host_rows)


def test_two_machines_of_one_model_stay_two_hosts(tmp_path):
    other = json.loads(EPYC.read_text())
    other["host"]["hostname"] = "another-box"
    p = tmp_path / "other.json"
    p.write_text(json.dumps(other))
    out = build_report([EPYC, p], None, tmp_path / "r", "same-model")
    merged = json.loads((out / "results.json").read_text())
    assert list(merged["hosts"]) == [EPYC_NAME, f"{EPYC_NAME} #2"]
    assert merged["superseded"] == 0


def test_skipped_variants_are_grouped_one_line_per_runtime_precision_and_reason_with_the_count():
    bf16 = "the CPU plugin offers no bf16 on this host; bf16 needs AVX512-BF16 or AMX"
    rows = [("tiny", a, "openvino", "bf16", bf16) for a in ("raw-only", "ratio-only", "concat-fusion", "drift")]
    rows += [("edge", "drift", "openvino", "bf16", bf16), ("tiny", "drift", "openvino", "bf16", bf16)]   # a repeat
    rows += [("tiny", "drift", "pt2", "fp32", "no working C++ compiler")]
    lines = skipped_lines(rows)
    assert lines == [
        f"OpenVINO bf16 skipped for 5 variants (tiny: raw-only, ratio-only, concat-fusion, drift; edge: drift): {bf16}",
        "PyTorch AOTInductor (.pt2) fp32 skipped for 1 variant (tiny: drift): no working C++ compiler"]


def test_the_first_screen_says_a_skip_reason_once_with_its_count(tiny_exports, tmp_path):
    """Two architectures whose OpenVINO bf16 the host cannot run (constructed, so this runs on
    every host), benched on two hosts: one banner line, the count 2, the reason once."""
    from drift_edge.records import skipped_artifact
    reason = "this CPU has neither AVX512-BF16 nor AMX-bf16"
    exports = tmp_path / "exports"
    results = []
    for arch in ("raw-only", "drift"):
        shutil.copytree(tiny_exports / "tiny" / arch, exports / "tiny" / arch)
        mp = exports / "tiny" / arch / "manifest.json"
        m = json.loads(mp.read_text())
        m["artifacts"] = [a for a in m["artifacts"] if (a["runtime"], a["precision"]) != ("openvino", "bf16")]
        m["artifacts"].append(skipped_artifact("model.xml", "openvino", "bf16", reason))
        mp.write_text(json.dumps(m))
        results += [{"arch": arch, "preset": "tiny", "runtime": "torch", "precision": "fp32", "threads": 1,
                     "batch": 1, "p50_ms": 1.0, "p90_ms": 1.1, "status": "ok", "weights": "random-init"}]
    paths = []
    for n, host in enumerate((json.loads(ICELAKE.read_text())["host"], json.loads(EPYC.read_text())["host"])):
        p = tmp_path / f"bench{n}.json"
        p.write_text(json.dumps({"schema_version": 1, "host": host, "settings": {}, "results": results}))
        paths.append(p)
    md = (build_report(paths, exports, tmp_path / "reports", "skip") / "report.md").read_text()
    head = _first_screen(md)
    assert head.count(reason) == 1
    (line,) = [x for x in head.splitlines() if reason in x]
    assert "OpenVINO bf16 skipped for 2 variants (tiny: raw-only, drift)" in line and "not failed" in line


def _emit_noise_and_news():
    logging.getLogger("torchao").warning(
        "Failed to load /venv/lib/python3.11/site-packages/torchao/_C_mxfp8.cpython-310-x86_64-linux-gnu.so: "
        "Could not load this library")
    warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated, use `isinstance(treespec, TreeSpec) and "
                  "treespec.is_leaf()` instead.", FutureWarning)
    logging.getLogger("torchao").error("quantize_ failed: RuntimeError: no kernel for int4 on this CPU")
    warnings.warn("TypedStorage is deprecated", UserWarning)


def _printed(caught, caplog) -> str:
    """What reached the user: the warnings shown (recorded here) and the log lines handled."""
    return "\n".join([str(w.message) for w in caught] + [r.getMessage() for r in caplog.records])


def test_known_library_noise_is_hidden_and_explained_once_and_real_errors_are_kept(caplog):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with LibraryNoise(show=False) as noise:
            _emit_noise_and_news()
    shown = _printed(caught, caplog)
    assert "Failed to load" not in shown and "LeafSpec" not in shown
    assert "quantize_ failed: RuntimeError: no kernel for int4 on this CPU" in shown   # an error stays
    assert "TypedStorage is deprecated" in shown                                       # another warning stays
    line = noise.summary()
    assert line.startswith("hid 2 known library notices") and "torchao" in line and "LeafSpec" in line


def test_known_library_lines_on_stderr_are_dropped_and_every_other_line_kept(capsys):
    import sys
    with LibraryNoise(show=False) as noise:
        print("Statistics collection ━━━━━━━━━━━━━━━━━━━ 100% 64/64 • 0:00:00 • 0:00:00", file=sys.stderr)
        print("Number of tensors : 74", file=sys.stderr)
        print("note: drift openvino:int8-static @1 reached 116 GFLOP/s", file=sys.stderr)
        sys.stderr.write("RuntimeError: Number of tensors : 3 does not match\n")
        sys.stderr.write("\rbench tiny:  50%")                   # a bar drawn in place goes through at once
        early = capsys.readouterr().err
        sys.stderr.write("\n")
    assert early.endswith("\rbench tiny:  50%")
    err = early + capsys.readouterr().err
    assert "Statistics collection" not in err and "Number of tensors : 74" not in err
    assert "reached 116 GFLOP/s" in err and "RuntimeError: Number of tensors : 3 does not match" in err
    assert noise.hidden == {"NNCF's calibration progress bars": 1, "ONNX Runtime's calibrator progress prints": 1}
    assert sys.stderr is not None and not hasattr(sys.stderr, "close_filter")   # restored


def test_known_noise_matches_only_its_own_message():
    assert known_noise("Failed to load /x/torchao/_C_cutlass_90a.abi3.so: boom", logger="torchao") is not None
    assert known_noise("Failed to load /x/mylib/model.so: boom", logger="torchao") is None
    assert known_noise("`isinstance(treespec, LeafSpec)` is deprecated", category=UserWarning) is None
    assert known_noise("Number of tensors : 3 mismatch") is None and known_noise("Number of tensors : 3") is not None
    assert all(n.pattern for n in KNOWN_NOISE)


def test_run_hides_known_noise_and_says_so_once_at_the_end(monkeypatch, capsys, caplog, recwarn):
    """``drift-edge run`` goes through LibraryNoise: the stage that emits noise (stand-in) keeps
    its real error lines, and the end says once what was hidden."""
    import drift_edge.commands.run as run_cmd

    def fake_run(args):
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            _emit_noise_and_news()
        return 0

    monkeypatch.setattr(run_cmd, "_run", fake_run)
    monkeypatch.delenv("DRIFT_EDGE_SHOW_LIBRARY_NOISE", raising=False)
    assert run_cmd.run(None) == 0
    shown, err = _printed(recwarn.list, caplog), capsys.readouterr().err
    assert "Failed to load" not in shown and "LeafSpec" not in shown
    assert "no kernel for int4" in shown and "TypedStorage" in shown
    assert err.count("known library notice") == 1 and err.startswith("hid 2 known library notices")
    caplog.clear()
    recwarn.clear()
    monkeypatch.setenv("DRIFT_EDGE_SHOW_LIBRARY_NOISE", "1")
    assert run_cmd.run(None) == 0
    shown, err = _printed(recwarn.list, caplog), capsys.readouterr().err
    assert "Failed to load" in shown and "LeafSpec" in shown and "known library notice" not in err
