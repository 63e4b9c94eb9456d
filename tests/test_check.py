import copy
import json
import tomllib

import pytest

from drift_edge.check import calibrate, check, evaluate, exit_code, merge
from drift_edge.profiles import load_profile

from builders import check_doc as doc
from builders import measured_retention as measured
from builders import paired_retention as retention
from cli_run import run


PROFILE = """
preset = "tiny"
threads = [2]
archs = ["drift"]
variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]
[[budgets]]
kind = "relative"
name = "int8/fp32"
variant = "onnxruntime:int8-static"
reference = "onnxruntime:fp32"
max_ratio = 0.5
[[budgets]]
kind = "relative"
name = "gemm"
variant = "onnxruntime:fp32"
reference = "gemm"
max_ratio = 0.2
[[budgets]]
kind = "absolute"
name = "abs"
variant = "onnxruntime:fp32"
p50_ms = 10.0
p90_ms = 12.0
[[budgets]]
kind = "accuracy"
name = "acc"
variant = "onnxruntime:int8-static"
max_drop_pts = 1.0
"""








@pytest.fixture
def profile(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(PROFILE)
    return load_profile(str(p))


@pytest.fixture
def measured_as(monkeypatch):
    """Stands in for check's own accuracy measurement in CLI tests (tests/test_check_measured.py
    runs the real one): the int8 record is measured as the table given."""
    box = {}

    def fake(profile, doc, exports="exports", log=None, allow_code=False):
        for r in doc["results"]:
            r.pop("retention_measured", None)
            if r["precision"] == "int8-static" and "table" in box:
                r["retention_measured"] = box["table"]
        return doc
    monkeypatch.setattr("drift_edge.check.measure_accuracy", fake)
    return lambda table: box.update(table=table)


def by(verdicts, budget, metric=None):
    return [v for v in verdicts if v.budget == budget and (metric is None or v.metric == metric)]


def test_all_within(profile):
    v = evaluate(profile, doc())
    assert exit_code(v) == 0 and all(x.verdict == "pass" for x in v)
    r = by(v, "int8/fp32")[0]
    assert r.measured == pytest.approx(0.4) and r.margin == pytest.approx(0.2)
    assert by(v, "gemm")[0].measured == pytest.approx(4.0 / 25.0)
    assert by(v, "acc")[0].measured == pytest.approx(0.5)  # 0.5 pts drop
    assert len(by(v, "abs")) == 2


def test_breached_named(profile):
    d = doc(int8=(3.0, 3.0, 3.0), delta=-0.03)
    v = evaluate(profile, d)
    assert exit_code(v) == 1
    assert by(v, "int8/fp32")[0].verdict == "FAIL" and by(v, "acc")[0].verdict == "FAIL"
    assert by(v, "gemm")[0].verdict == "pass"


def test_median_over_rounds_ignores_one_bad_round(profile):
    v = evaluate(profile, doc(int8=(1.6, 40.0, 1.6)))
    assert by(v, "int8/fp32")[0].verdict == "pass"


def test_breached_then_recovered_on_remeasure(profile):
    d = doc(int8=(3.0, 3.0))
    asked = []

    def remeasure(keys):
        asked.append(keys)
        new = doc(fp32=(4.0, 4.0, 4.0), int8=(1.5, 1.5, 1.5))
        return new

    v, merged = check(profile, d, remeasure=remeasure)
    # only the breached variant and its reference are re-measured
    assert asked == [{("drift", "onnxruntime", "int8-static", 2), ("drift", "onnxruntime", "fp32", 2)}]
    r = by(v, "int8/fp32")[0]
    assert r.verdict == "pass" and r.remeasured and r.rounds == 5
    assert exit_code(v) == 0
    rec8 = [x for x in merged["results"] if x["precision"] == "int8-static"][0]
    assert rec8["round_p50_ms"] == [3.0, 3.0, 1.5, 1.5, 1.5] and rec8["remeasured"]


def test_breached_and_confirmed_on_remeasure(profile):
    v, _ = check(profile, doc(int8=(3.0, 3.0)), remeasure=lambda keys: doc(int8=(3.1, 3.1, 3.1)))
    assert exit_code(v) == 1 and by(v, "int8/fp32")[0].remeasured


def test_relative_budgets_unchanged_when_all_latencies_scale(profile):
    base = doc()
    v0 = {(x.budget, x.metric): (x.verdict, x.measured) for x in evaluate(profile, base)
          if x.kind == "relative"}
    for k in (0.25, 3.0, 17.0):
        d = copy.deepcopy(base)
        for r in d["results"]:
            for f in ("p50_ms", "p90_ms", "round_p50_ms", "round_p90_ms"):
                r[f] = [x * k for x in r[f]] if isinstance(r[f], list) else r[f] * k
        d["host"]["gemm_unit_ms"] = {t: x * k for t, x in d["host"]["gemm_unit_ms"].items()}
        vk = {(x.budget, x.metric): (x.verdict, x.measured) for x in evaluate(profile, d)
              if x.kind == "relative"}
        assert vk.keys() == v0.keys()
        for key, (verdict, measured) in v0.items():
            assert vk[key][0] == verdict and vk[key][1] == pytest.approx(measured)


def test_missing_measurement_is_bad_input(profile, tmp_path, capsys):
    d = doc()
    d["results"] = d["results"][:1]
    assert exit_code(evaluate(profile, d)) == 2
    res = tmp_path / "r.json"
    res.write_text(json.dumps(d))
    assert run("check", "--profile", profile.path, "--results", res, "--reports", "") == 2
    assert "no measurement" in capsys.readouterr().err


def test_check_results_cli_exit_codes_and_json(profile, tmp_path, capsys, measured_as):
    measured_as(measured(-0.005))
    res, out = tmp_path / "r.json", tmp_path / "v.json"
    res.write_text(json.dumps(doc()))
    assert run("check", "--profile", profile.path, "--results", res, "--json", out, "--reports", "") == 0
    data = json.loads(out.read_text())
    assert data["schema_version"] == 1 and len(data["verdicts"]) == 5 and data["results"]
    res.write_text(json.dumps(doc(int8=(3.0, 3.0, 3.0))))
    assert run("check", "--profile", profile.path, "--results", res, "--reports", "") == 1
    err = capsys.readouterr().err
    assert "int8/fp32 drift onnxruntime:int8-static @2" in err and "measured 0.750x > budget 0.500x" in err
    res.write_text("{not json")
    assert run("check", "--profile", profile.path, "--results", res) == 2
    res.write_text(json.dumps({"schema_version": 1, "results": []}))
    assert run("check", "--profile", profile.path, "--results", res) == 2


def test_calibrate_writes_a_loadable_profile(profile, tmp_path):
    raw = calibrate(profile, doc(fp32=(4.0, 4.0, 4.0)), 0.25)
    from drift_edge.check import write_profile
    out = write_profile(raw, tmp_path / "cal.toml", "# header\n")
    p = load_profile(str(out))
    cal = [b for b in p.budgets if b.source == "calibrated"]
    assert {(b.variants[0], b.threads[0]) for b in cal} == {(("onnxruntime", "fp32"), 2),
                                                            (("onnxruntime", "int8-static"), 2)}
    fp = [b for b in cal if b.variants[0] == ("onnxruntime", "fp32")][0]
    assert fp.p50_ms == pytest.approx(5.0)
    assert not any(b.kind == "absolute" and b.source != "calibrated" for b in p.budgets)
    assert {b.name for b in p.budgets if b.kind != "absolute"} == {"int8/fp32", "gemm", "acc"}
    assert tomllib.loads(out.read_text())["calibration"]["margin"] == 0.25


def test_calibrate_refuses_without_out_unless_marked(profile, capsys):
    assert run("check", "--profile", profile.path, "--calibrate") == 2
    assert "--out" in capsys.readouterr().err


def test_merge_keeps_best_gemm():
    d = merge(doc(gemm_ms=25.0), doc(gemm_ms=20.0))
    assert d["host"]["gemm_unit_ms"]["2"] == 20.0


E2E = """
name = "e2e"
preset = "tiny"
threads = [2]
archs = ["drift"]
variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]
[[budgets]]
kind = "relative"
name = "ort int8-static/fp32"
variant = "onnxruntime:int8-static"
reference = "onnxruntime:fp32"
max_ratio = 3.0
"""


@pytest.mark.slow
def test_end_to_end_check_catches_injected_slowdown(tiny_exports, tmp_path, monkeypatch, capsys):
    """Measured for real (the tiny exports of the session, a profile of its own so a change to the
    shipped profiles cannot hide it): a 30 ms delay injected into the int8 variant breaks its
    relative budget, is re-measured, and fails the check."""
    exports = tiny_exports
    prof = tmp_path / "e2e.toml"
    prof.write_text(E2E)
    monkeypatch.setenv("DRIFT_EDGE_INJECT_DELAY_MS", "drift:onnxruntime:int8-static=30")
    out = tmp_path / "check.json"
    rc = run("check", "--profile", prof, "--exports", exports, "--quick", "--json", out, "--reports", "",
             "--no-progress")
    captured = capsys.readouterr()
    assert rc == 1, captured.out + captured.err
    assert "ort int8-static/fp32 drift onnxruntime:int8-static @2" in captured.err
    data = json.loads(out.read_text())
    bad = [v for v in data["verdicts"] if v["budget"] == "ort int8-static/fp32" and v["arch"] == "drift"][0]
    assert bad["verdict"] == "FAIL" and bad["remeasured"] and bad["rounds"] >= 2
    assert bad["measured_ms"] > 30
    slowed = [r for r in data["results"] if r["arch"] == "drift" and r["variant"] == "onnxruntime:int8-static"][0]
    assert slowed["injected_delay_ms"] == 30 and slowed["threads_in_force"] == 2
    # records of the other variants carry no injection
    assert all(not r.get("injected_delay_ms") for r in data["results"] if r is not slowed)


COVERAGE = """
preset = "tiny"
threads = [2]
archs = ["drift"]
variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]
[[budgets]]
kind = "coverage"
name = "int8 coverage"
variant = "onnxruntime:int8-static"
min_int8_mac_share = 0.95
max_float_convs = 0
"""


@pytest.mark.parametrize("share, convs, verdicts", [
    (1.0, 0, ["pass", "pass"]),
    (0.74, 0, ["FAIL", "pass"]),          # the fallback kept a quarter of the MACs in float
    (1.0, 40, ["pass", "FAIL"]),          # ONNX Runtime left 40 convolutions float (the S8S8 regression)
])
def test_coverage_budget_catches_a_fall_back_to_float_kernels_without_timing(tmp_path, share, convs, verdicts):
    p = tmp_path / "cov.toml"
    p.write_text(COVERAGE)
    d = doc()
    d["results"][1].update(int8_mac_share=share, float_conv_unexpected=convs)
    got = [v.verdict for v in evaluate(load_profile(str(p)), d)]
    assert got == verdicts
    assert exit_code(evaluate(load_profile(str(p)), d)) == (0 if verdicts == ["pass", "pass"] else 1)


def test_coverage_budget_without_a_census_cannot_pass(tmp_path):
    p = tmp_path / "cov.toml"
    p.write_text(COVERAGE)
    vs = evaluate(load_profile(str(p)), doc())      # no int8_mac_share / float_conv_unexpected recorded
    assert {v.verdict for v in vs} == {"missing"} and exit_code(vs) == 2


def test_coverage_budget_needs_a_threshold(tmp_path):
    p = tmp_path / "cov.toml"
    p.write_text(COVERAGE.replace("min_int8_mac_share = 0.95\nmax_float_convs = 0\n", ""))
    with pytest.raises(Exception, match="min_int8_mac_share"):
        load_profile(str(p))


# ---------------------------------------------------------------- accuracy budgets on the interval


def acc_doc(cells, claimed=None, **kw):
    """A record with what check measured (``retention_measured``) and what the manifest claims."""
    n11, b, c, n00 = cells
    d = doc(delta=-(b - c) / (n11 + b + c + n00))
    d["results"][1]["retention_measured"] = retention(*cells)
    d["results"][1]["retention"] = retention(*(claimed or cells))
    d["results"][1].update(kw)
    return d


@pytest.mark.parametrize("cells, verdict, code", [
    ((1900, 10, 5, 85), "pass", 0),             # drop 0.25 pts: within the 1 pt budget
    ((1800, 100, 10, 90), "FAIL", 1),           # 4.5 pts, interval [3.5, 5.6] above 1 pt, p ~ 1e-19
    ((180, 5, 1, 14), "inconclusive", 0),       # 2 pts on 200 samples: interval [-0.8, 5.2], p = 0.22
    ((1950, 30, 5, 15), "inconclusive", 0),     # 1.25 pts, p ~ 2e-5, but the interval [0.68, 1.9] reaches 1 pt
])
def test_accuracy_budget_is_judged_on_the_paired_interval(profile, cells, verdict, code):
    from drift_edge import retention as R
    n11, b, c, n00 = cells
    vs = evaluate(profile, acc_doc(cells))
    v = by(vs, "acc")[0]
    assert v.verdict == verdict and v.rule == "interval"
    assert v.measured == pytest.approx(100 * (b - c) / sum(cells))
    lo, hi = R.paired_difference_ci(*cells)
    assert list(v.drop_ci_pts) == pytest.approx([100 * lo, 100 * hi])
    assert v.mcnemar_p == pytest.approx(R.mcnemar_exact(b, c)) and (v.n, v.b, v.c) == (sum(cells), b, c)
    assert exit_code(vs) == code
    if verdict == "inconclusive":
        assert v.n_to_decide == R.n_to_decide(*cells, tolerance=0.01) and v.n_to_decide > sum(cells)
        assert f"about {v.n_to_decide} held-out samples would decide" in v.note
        assert f"McNemar p={v.mcnemar_p:.3g}" in v.note and "does not fail the check" in v.note


def test_a_measurement_that_comes_with_the_results_is_not_taken(profile, tmp_path):
    from drift_edge.check import measure_accuracy
    d = acc_doc((1900, 10, 5, 85))                                  # a results file "measured" elsewhere
    measure_accuracy(profile, d, tmp_path / "no-exports")
    assert "retention_measured" not in d["results"][1]
    assert by(evaluate(profile, d), "acc")[0].verdict == "missing"


def test_an_accuracy_budget_is_never_judged_on_the_manifest_claim(profile):
    """An int8 file that answers one class for everything carried a manifest claiming no drop:
    the claim alone is no measurement (missing, exit 2, the claim in the note); the measurement
    decides, whatever the claim says."""
    d = doc(delta=None)                                            # nothing measured
    d["results"][1]["retention"] = retention(1900, 5, 5, 90)       # claims 0.00 pts
    vs = evaluate(profile, d)
    v = by(vs, "acc")[0]
    assert v.verdict == "missing" and v.measured is None and exit_code(vs) == 2
    assert "not measured by check" in v.note and "which says 0.00 pts" in v.note
    v = by(evaluate(profile, acc_doc((1000, 500, 10, 490), claimed=(1900, 5, 5, 90))), "acc")[0]
    assert v.verdict == "FAIL" and v.source == "measured by check" and v.claimed_drop_pts == 0.0


def test_random_init_accuracy_budget_is_na_even_with_counts(profile):
    vs = evaluate(profile, acc_doc((1800, 100, 10, 90), weights="random-init"))
    v = by(vs, "acc")[0]
    assert v.verdict == "n/a" and v.measured is None and exit_code(vs) == 0


def test_check_results_cli_prints_and_explains_an_inconclusive_budget(profile, tmp_path, capsys, measured_as):
    res, out = tmp_path / "r.json", tmp_path / "v.json"
    res.write_text(json.dumps(acc_doc((180, 5, 1, 14))))
    measured_as(retention(180, 5, 1, 14))
    assert run("check", "--profile", profile.path, "--results", res, "--json", out, "--reports", "") == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if line.startswith("acc "))
    assert "inconclusive" in row and "2.00 pts [" in row
    expl = next(line for line in printed.splitlines() if line.startswith("inconclusive: acc drift"))
    assert "95 % interval [-0.82, 5.16]" in expl and "McNemar p=0.219" in expl and "n=200, b=5, c=1" in expl
    v = [x for x in json.loads(out.read_text())["verdicts"] if x["budget"] == "acc"][0]
    assert v["verdict"] == "inconclusive" and v["n_to_decide"] == 1180
    # significant: a failed check, explained on stderr
    res.write_text(json.dumps(acc_doc((1800, 100, 10, 90))))
    measured_as(retention(1800, 100, 10, 90))
    assert run("check", "--profile", profile.path, "--results", res, "--reports", "") == 1
    err = capsys.readouterr().err
    assert "acc drift onnxruntime:int8-static" in err and "significantly beyond the 1 pts budget" in err


@pytest.mark.parametrize("bad, field", [
    ("not-an-object", "retention must be an object or null"),
    ({"n": 10, "both_right": 5, "b": 1, "c": 1, "both_wrong": 1}, "!= n = 10"),
    ({"n": 3, "both_right": 2, "b": -1, "c": 1, "both_wrong": 1}, "retention.b must be a non-negative integer"),
    ({"drop_ci_pts": [2.0, 1.0]}, "retention.drop_ci_pts must be [low, high]"),
    ({"verdict": "maybe"}, "retention.verdict 'maybe'"),
    ({"top1_agreement": 1.5}, "retention.top1_agreement is a fraction"),
])
def test_results_with_a_malformed_retention_are_bad_input(profile, tmp_path, capsys, bad, field):
    from drift_edge.bench.schema import validate_results
    d = doc()
    d["results"][1]["retention"] = bad
    errs = validate_results(d, "r")
    assert errs and field in errs[0]
    res = tmp_path / "r.json"
    res.write_text(json.dumps(d))
    assert run("check", "--profile", profile.path, "--results", res, "--reports", "") == 2
    assert field in capsys.readouterr().err
    d["results"][1]["retention"] = retention(1900, 10, 5, 85)      # the real shape passes
    d["results"][1]["retention"].update(accuracy_ci=[0.9, 0.97], drop_ci_pts=[-0.2, 0.7], verdict="ok",
                                        n_to_decide=None, mcnemar_p=0.3)
    assert validate_results(d, "r") == [] and validate_results({**d, "results": [{**d["results"][1],
                                                                                   "retention": None}]}, "r") == []


def test_results_timed_on_files_the_export_no_longer_holds_are_refused(profile, tiny_exports, tmp_path, capsys):
    import shutil
    exports = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "drift", exports / "tiny" / "drift")
    man = json.loads((exports / "tiny" / "drift" / "manifest.json").read_text())
    sha = {(a["runtime"], a["precision"]): a["sha256"] for a in man["artifacts"] if a.get("sha256")}
    d = doc()
    d["results"][0]["sha256"] = sha[("onnxruntime", "fp32")]          # the file the export holds
    d["results"][1]["sha256"] = "0" * 64                              # another file
    res = tmp_path / "r.json"
    res.write_text(json.dumps(d))
    assert run("check", "--profile", profile.path, "--results", res, "--exports", exports, "--reports", "") == 2
    err = capsys.readouterr().err
    assert "drift onnxruntime:int8-static @2 was timed on sha256 000000000000" in err and "re-measure" in err


def test_signed_results_verify_and_a_changed_number_does_not(profile, tmp_path, capsys, monkeypatch, measured_as):
    from drift_edge.trust import sign_results
    measured_as(measured(-0.005))
    monkeypatch.setenv("DRIFT_EDGE_RESULTS_KEY", "shared-ci-secret")
    res = tmp_path / "r.json"
    signed = sign_results(doc())
    res.write_text(json.dumps(signed))
    assert run("check", "--profile", profile.path, "--results", res, "--require-signed", "--reports", "") == 0
    signed["results"][1]["round_p50_ms"] = [0.1, 0.1, 0.1]          # a faster int8, after signing
    res.write_text(json.dumps(signed))
    assert run("check", "--profile", profile.path, "--results", res, "--require-signed", "--reports", "") == 2
    assert "signature does not verify" in capsys.readouterr().err
    res.write_text(json.dumps(doc()))
    assert run("check", "--profile", profile.path, "--results", res, "--require-signed", "--reports", "") == 2
    assert "is not signed" in capsys.readouterr().err
