"""The CI profile judges latency on every host class: tight budgets where a class was measured,
a class-free floor where none was, and a check that judged nothing never reads as a pass.

Results of a real Ice Lake (AVX-512 VNNI) run are the base (tests/data/hosts/, copied from the
recorded `check --profile ci` of that host); the other classes are the same document with the
host's ISA flags and the int8/fp32 ratios recorded on that class (profiles/ci.toml comments), so
every case is decided by the data, never by the host the tests run on."""
import copy
import json
from pathlib import Path

import pytest

from cli_run import run
from drift_edge.check import FAIL, PASS, evaluate, unjudged_latency
from drift_edge.hostinfo import ISA_FLAGS
from drift_edge.profiles import load_profile

VNNI_RESULTS = Path(__file__).parent / "data" / "hosts" / "intel-icelake-avx512vnni" / "check-ci.json"
INT8 = (("openvino", "int8-static", "openvino"), ("onnxruntime", "int8-static", "onnxruntime"))
#: flags that make each class (drift_edge.hostinfo.classify)
CLASS_FLAGS = {"avx2": {"avx2"}, "avx512_vnni": {"avx2", "avx512f", "avx512_vnni"},
               "amx": {"avx2", "avx512f", "avx512_vnni", "amx_tile", "amx_int8"},
               "avx512": {"avx2", "avx512f"}, "neon_dotprod": {"asimd", "asimddp"}}
#: the largest int8/fp32 of unchanged code recorded per class (profiles/ci.toml), (runtime, arch)
UNCHANGED = {
    "avx2": {("openvino", "drift"): 0.511, ("openvino", "raw-only"): 0.472,
             ("onnxruntime", "drift"): 0.636, ("onnxruntime", "raw-only"): 0.605},
    "avx512_vnni": {("openvino", "drift"): 0.328, ("openvino", "raw-only"): 0.347,
                    ("onnxruntime", "drift"): 0.498, ("onnxruntime", "raw-only"): 0.538},
    "amx": {("openvino", "drift"): 0.158, ("openvino", "raw-only"): 0.153,
            ("onnxruntime", "drift"): 0.58, ("onnxruntime", "raw-only"): 0.40},
}
MS_FIELDS = ("p50_ms", "p90_ms", "p99_ms", "mean_ms", "min_ms")


def vnni_doc() -> dict:
    return json.loads(VNNI_RESULTS.read_text())


def as_class(doc: dict, cls: str) -> dict:
    d = copy.deepcopy(doc)
    d["host"]["isa"] = {f: f in CLASS_FLAGS[cls] for f in ISA_FLAGS}
    d["host"]["machine"] = "aarch64" if cls.startswith("neon") else "x86_64"
    d["host"]["host_class"] = cls
    return d


def _find(doc, arch, runtime, precision):
    return next(r for r in doc["results"] if (r["arch"], r["runtime"], r["precision"]) == (arch, runtime, precision))


def set_ratio(doc: dict, runtime: str, arch: str, ratio: float) -> None:
    """The int8 variant of ``runtime`` timed at ``ratio`` x its fp32, round by round."""
    fp32, int8 = _find(doc, arch, runtime, "fp32"), _find(doc, arch, runtime, "int8-static")
    for k in ("round_p50_ms", "round_p90_ms"):
        int8[k] = [x * ratio for x in fp32[k]]
    for k in MS_FIELDS:
        if fp32.get(k) is not None:
            int8[k] = fp32[k] * ratio


def slow_int8(doc: dict, factor: float) -> None:
    """Every int8 variant ``factor`` x slower (what DRIFT_EDGE_INJECT_DELAY_MS does end to end)."""
    for r in doc["results"]:
        if r["precision"] == "int8-static":
            r["round_p50_ms"] = [x * factor for x in r["round_p50_ms"]]
            r["round_p90_ms"] = [x * factor for x in r["round_p90_ms"]]
            for k in MS_FIELDS:
                if r.get(k) is not None:
                    r[k] *= factor


def doc_of(cls: str) -> dict:
    d = as_class(vnni_doc(), cls)
    for (rt, arch), ratio in UNCHANGED.get(cls, {}).items():
        set_ratio(d, rt, arch, ratio)
    return d


def judged(verdicts, kind="relative"):
    return [v for v in verdicts if v.kind == kind and v.verdict in (PASS, FAIL)]


def check_cli(tmp_path, doc, profile="ci"):
    res = tmp_path / "results.json"
    res.write_text(json.dumps(doc))
    return run("check", "--profile", str(profile), "--results", str(res), "--exports", str(tmp_path / "none"),
               "--reports", "")


@pytest.mark.parametrize("cls", ["avx2", "avx512_vnni", "amx"])
def test_ci_profile_judges_tight_int8_budgets_of_both_archs_on_every_measured_class(cls):
    verdicts = evaluate(load_profile("ci"), doc_of(cls))
    tight = [v for v in judged(verdicts) if v.host_classes == (cls,) and "int8" in v.variant]
    assert {(v.arch, v.variant) for v in tight} == {
        (a, f"{rt}:int8-static") for a in ("drift", "raw-only") for rt in ("openvino", "onnxruntime")}


@pytest.mark.parametrize("cls", ["avx2", "avx512_vnni", "amx"])
def test_unchanged_code_passes_at_the_largest_ratio_recorded_on_its_class(tmp_path, cls, capsys):
    assert check_cli(tmp_path, doc_of(cls)) == 0, capsys.readouterr()


@pytest.mark.parametrize("cls", ["avx2", "avx512_vnni", "amx"])
def test_a_1_7x_slowdown_of_the_int8_variants_fails_on_every_measured_class(tmp_path, cls, capsys):
    d = doc_of(cls)
    slow_int8(d, 1.7)
    assert check_cli(tmp_path, d) == 1
    err = capsys.readouterr().err
    assert "budget(s) broken" in err and "int8/fp32" in err


def test_the_recorded_vnni_run_passes_and_its_1_7x_slowdown_fails(tmp_path, capsys):
    assert check_cli(tmp_path, vnni_doc()) == 0
    d = vnni_doc()
    slow_int8(d, 1.7)
    assert check_cli(tmp_path, d) == 1
    broken = {v.arch for v in evaluate(load_profile("ci"), d)
              if v.verdict == FAIL and v.host_classes == ("avx512_vnni",)}
    assert broken == {"drift", "raw-only"}


@pytest.mark.parametrize("cls", ["avx512", "neon_dotprod"])
def test_the_floor_catches_int8_falling_back_to_float_on_a_class_nobody_measured(tmp_path, cls, capsys):
    d = as_class(vnni_doc(), cls)
    assert check_cli(tmp_path, d) == 0                      # int8 that runs int8: judged by the floor, holds
    verdicts = evaluate(load_profile("ci"), d)
    assert {v.budget for v in judged(verdicts) if "int8" in v.variant} == {"openvino int8/fp32 floor",
                                                                           "ort int8/fp32 floor"}
    for rt, _, _ in INT8:                                 # int8 as slow as its fp32: float kernels
        for arch in ("drift", "raw-only"):
            set_ratio(d, rt, arch, 1.0)
    assert check_cli(tmp_path, d) == 1
    assert "floor" in capsys.readouterr().err


def test_the_floor_catches_a_1_7x_slowdown_where_int8_buys_what_avx2_buys(tmp_path, capsys):
    d = as_class(vnni_doc(), "avx512")                   # AVX-512 without VNNI: int8 through vpmaddubsw, as AVX2
    for (rt, arch), ratio in UNCHANGED["avx2"].items():
        set_ratio(d, rt, arch, ratio)
    slow_int8(d, 1.7)
    assert check_cli(tmp_path, d) == 1


OTHER_CLASS_ONLY = """
name = "amx-only"
preset = "edge"
threads = [2]
archs = ["raw-only", "drift"]
variants = ["openvino:fp32", "openvino:int8-static"]
{extra}
[[budgets]]
kind = "relative"
name = "openvino int8/fp32"
host_class = ["amx"]
variant = "openvino:int8-static"
reference = "openvino:fp32"
max_ratio = 0.2
"""


def test_a_profile_whose_latency_budgets_all_name_another_class_exits_1(tmp_path, capsys):
    prof = tmp_path / "amx-only.toml"
    prof.write_text(OTHER_CLASS_ONLY.format(extra=""))
    assert check_cli(tmp_path, vnni_doc(), prof) == 1
    captured = capsys.readouterr()
    assert "nothing judged" in captured.err and "avx512_vnni" in captured.err
    assert "hold" not in captured.out.splitlines()[-1]


def test_a_profile_may_say_on_purpose_that_judging_no_latency_is_fine(tmp_path):
    prof = tmp_path / "amx-only.toml"
    prof.write_text(OTHER_CLASS_ONLY.format(extra="allow_unjudged_latency = true"))
    assert check_cli(tmp_path, vnni_doc(), prof) == 0


@pytest.mark.parametrize("blank", [
    lambda h: h.update(isa={}),
    lambda h: h.update(isa={f: None for f in ISA_FLAGS}, host_class=None),
    lambda h: h.update(cpu_model=""),
])
def test_results_whose_host_record_is_blanked_do_not_pass_class_scoped_budgets(tmp_path, blank, capsys):
    d = vnni_doc()
    d["host"].pop("host_class")
    blank(d["host"])
    assert check_cli(tmp_path, d) == 1
    assert "no host record" in capsys.readouterr().err


def test_a_profile_without_latency_budgets_is_not_asked_to_judge_latency():
    prof = load_profile("ci-tiny")
    assert unjudged_latency(prof, {"host": {}}, []) is None


def test_allow_unjudged_latency_must_be_a_boolean(tmp_path, capsys):
    prof = tmp_path / "p.toml"
    prof.write_text(OTHER_CLASS_ONLY.format(extra='allow_unjudged_latency = "yes"'))
    assert check_cli(tmp_path, vnni_doc(), prof) == 2
    assert "allow_unjudged_latency must be true or false" in capsys.readouterr().err


def test_results_judged_with_no_export_at_hand_say_they_were_compared_with_nothing(tmp_path, capsys):
    assert check_cli(tmp_path, vnni_doc()) == 0
    err = capsys.readouterr().err
    assert "no export under" in err and "compared with no manifest" in err and "--require-signed" in err
