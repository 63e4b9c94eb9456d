"""Every file a user hands drift-edge (results, robustness results, profiles, manifests) is read
the same guarded way (drift_edge.fileio): a file nested 100,000 deep, one that is not UTF-8,
/dev/zero, duplicate keys or NaN give exit 2 in one line, before any work, never a traceback."""
from __future__ import annotations

import json
import os
import shutil

import pytest

from cli_run import run

DEEP_JSON = "[" * 100_000 + "]" * 100_000
DEEP_TOML = "a = " + "[" * 100_000 + "]" * 100_000 + "\n"
BAD = {
    "deeply nested": DEEP_JSON.encode(),
    "not UTF-8": b'{"schema_version": 1, "name": "\xff\xfe"}',
    "duplicate key": b'{"schema_version": 1, "schema_version": 2, "results": []}',
    "NaN": b'{"schema_version": 1, "results": [{"p50_ms": NaN}]}',
}


def results_doc(tiny_exports):
    from builders import check_doc as doc
    return doc()


def place(tmp_path, case):
    if case == "/dev/zero":
        if not os.path.exists("/dev/zero"):
            pytest.skip("no /dev/zero here")
        return "/dev/zero"
    p = tmp_path / "file.json"
    p.write_bytes(BAD[case])
    return p


def one_line_exit_2(rc, capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


CASES = [*BAD, "/dev/zero"]


@pytest.mark.parametrize("case", CASES)
def test_check_results(case, tmp_path, capsys):
    from drift_edge.profiles import PROFILE_DIR
    bad = place(tmp_path, case)
    msg = one_line_exit_2(run("check", "--profile", PROFILE_DIR / "ci-tiny.toml", "--results", bad, "--reports", ""),
                          capsys)
    assert f"results {bad}" in msg


@pytest.mark.parametrize("case", CASES)
def test_report_results(case, tmp_path, capsys):
    bad = place(tmp_path, case)
    msg = one_line_exit_2(run("report", "--results", bad, "--out", tmp_path / "reports"), capsys)
    assert f"bench results {bad}" in msg
    assert not (tmp_path / "reports").exists()


@pytest.mark.parametrize("case", [*CASES, "malformed"])
def test_report_robustness(case, tiny_exports, tmp_path, capsys):
    from builders import check_doc as doc
    res = tmp_path / "bench.json"
    d = doc()
    for r in d["results"]:
        r["preset"] = "tiny"
    res.write_text(json.dumps(d))
    if case == "malformed":      # valid JSON, the wrong shape: it was never validated
        bad = tmp_path / "rob.json"
        bad.write_text(json.dumps({"schema_version": 1, "preset": "tiny", "weights": "trained",
                                   "results": [{"arch": "drift", "accuracy": "high"}], "retention": []}))
    else:
        bad = place(tmp_path, case)
    msg = one_line_exit_2(run("report", "--results", res, "--robustness", bad, "--out", tmp_path / "reports"),
                          capsys)
    assert "robustness" in msg
    assert not (tmp_path / "reports").exists()


@pytest.mark.parametrize("content", [DEEP_TOML.encode(), b'name = "\xff"\n', "deep nesting via tables"])
def test_profiles(content, tmp_path, capsys):
    p = tmp_path / "p.toml"
    if content == "deep nesting via tables":
        content = ("preset = \"tiny\"\nthreads = [1]\nvariants = [\"onnxruntime:fp32\"]\nx = " + "{a = " * 40
                   + "1" + "}" * 40 + "\n").encode()
    p.write_bytes(content)
    msg = one_line_exit_2(run("check", "--profile", p, "--results", p), capsys)
    assert f"profile {p}" in msg


@pytest.mark.parametrize("case", [*BAD, "deep manifest"])
def test_manifests(case, tiny_exports, tmp_path, capsys):
    d = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    if case == "deep manifest":
        m = json.loads((d / "manifest.json").read_text())
        deep = 1
        for _ in range(60):
            deep = {"x": deep}
        m["config"]["extra"] = deep
        (d / "manifest.json").write_text(json.dumps(m))
    else:
        (d / "manifest.json").write_bytes(BAD[case])
    msg = one_line_exit_2(run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only",
                              "--quick", "--reports", ""), capsys)
    assert "manifest" in msg and "no export for" not in msg


# --------------------------------------------------------------------------- outputs
def test_no_output_goes_into_an_export_folder_or_over_a_file_drift_edge_did_not_write(tiny_exports, tmp_path,
                                                                                       capsys):
    """`check --calibrate --out <export>/manifest.json` once replaced a manifest with TOML (exit 0);
    every output path is now checked before any measurement."""
    d = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    before = (d / "manifest.json").read_bytes()
    from drift_edge.profiles import PROFILE_DIR
    msg = one_line_exit_2(run("check", "--profile", PROFILE_DIR / "ci-tiny.toml", "--exports", tmp_path / "exports",
                              "--calibrate", "--out", d / "manifest.json", "--reports", ""), capsys)
    assert "inside the export folder" in msg
    msg = one_line_exit_2(run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only",
                              "--quick", "--json", d / "bench.json", "--reports", ""), capsys)
    assert "inside the export folder" in msg
    mine = tmp_path / "notes.json"
    mine.write_text('{"my": "notes"}')
    msg = one_line_exit_2(run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only",
                              "--quick", "--json", mine, "--reports", ""), capsys)
    assert "was not written by drift-edge" in msg and mine.read_text() == '{"my": "notes"}'
    assert (d / "manifest.json").read_bytes() == before


def test_a_bad_margin_is_refused_before_any_measurement(tmp_path, capsys):
    from drift_edge.profiles import PROFILE_DIR
    msg = one_line_exit_2(run("check", "--profile", PROFILE_DIR / "example-raspberry-pi-5.toml", "--calibrate",
                              "--margin", "50", "--out", tmp_path / "p.toml", "--exports", tmp_path / "none"), capsys)
    assert "--margin" in msg


@pytest.mark.parametrize("edit, says", [
    (lambda m: m["artifacts"].extend([dict(m["artifacts"][0]) for _ in range(10_000)]), "artifact records"),
    (lambda m: m["artifacts"].append(dict(m["artifacts"][0])), "a second record of"),
    (lambda m: m["artifacts"][1].update(int8_mac_share=7.5), "must be a fraction in [0, 1]"),
])
def test_manifest_sanity_bounds(edit, says, tiny_exports, tmp_path, capsys):
    """10,000 duplicate records once planned a 7-hour bench; a 750 % int8 share was shown."""
    d = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    m = json.loads((d / "manifest.json").read_text())
    edit(m)
    (d / "manifest.json").write_text(json.dumps(m))
    msg = one_line_exit_2(run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only",
                              "--quick", "--reports", ""), capsys)
    assert says in msg


def test_a_runtime_error_message_carries_its_reason_not_its_source_location(tiny_exports, tmp_path, capsys):
    """OpenVINO's messages start with "Exception from src/inference/src/cpp/core.cpp:105:"; the
    line shown is the one that says what is wrong."""
    import hashlib
    d = tmp_path / "exports" / "tiny" / "raw-only"
    shutil.copytree(tiny_exports / "tiny" / "raw-only", d)
    xml = (d / "model.xml").read_bytes().replace(b"<layers>", b"<layers><layer id=\"x\" type=\"NoSuchOp\"/>", 1)
    (d / "model.xml").write_bytes(xml)
    m = json.loads((d / "manifest.json").read_text())
    for a in m["artifacts"]:
        if a["path"] == "model.xml":
            a.update(sha256=hashlib.sha256(xml).hexdigest(), bytes=len(xml))
    (d / "manifest.json").write_text(json.dumps(m))
    from drift_edge import runtime
    from drift_edge.errors import BadInput
    with pytest.raises(BadInput) as e:
        runtime.load(d, runtime="openvino", precision="fp32")
    msg = str(e.value)
    assert "OpenVINO cannot" in msg and not msg.rstrip().endswith(".cpp:105:") and "core.cpp:" not in msg


def test_console_and_markdown_never_pass_escape_codes_or_raw_html_through():
    from drift_edge.mdtable import console, markdown
    from drift_edge.report.markdown import text
    evil = "drift\x1b]0;owned\x07<img src=x onerror=alert(1)>"
    assert "\x1b" not in console(["arch"], [[evil]]) and "\\x1b" in console(["arch"], [[evil]])
    assert "<img" not in markdown(["arch"], [[evil]]) and "&lt;img" in markdown(["arch"], [[evil]])
    assert "<img" not in text(evil) and "\x07" not in text(evil)


def test_a_commands_results_go_to_json_a_stamped_file_and_latest(tmp_path):
    """The one results writer of bench and profile: --json, a stamped file and latest-<kind>.json,
    and two runs never share a stamped file."""
    from drift_edge.fileio import write_results
    doc = {"kind": "k", "n": 1}
    a = write_results(doc, "profile", "edge", tmp_path / "out.json", tmp_path / "reports")
    b = write_results({**doc, "n": 2}, "profile", "edge", None, tmp_path / "reports")
    assert a[0] == tmp_path / "out.json" and a[2] == b[1] == tmp_path / "reports" / "latest-profile.json"
    stamped = sorted(p.name for p in (tmp_path / "reports").glob("profile-edge-*.json"))
    assert len(stamped) == 2 and a[1].name in stamped and b[0].name in stamped
    assert json.loads(b[1].read_text())["n"] == 2
    assert write_results(doc, "bench", "tiny") == []                 # nothing asked, nothing written
