import json
from pathlib import Path

import pytest

from drift_edge.errors import BadInput
from drift_edge.profiles import load_profile, parse_profile
from cli_run import run

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", ["ci", "i7-10700", "example-raspberry-pi-5", "example-jetson-orin-nano-cpu"])
def test_shipped_profiles_load(name):
    p = load_profile(str(ROOT / "profiles" / f"{name}.toml"))
    assert p.name == name and p.budgets


def test_ci_profile_guards_int8_speed_where_it_matters_and_is_portable():
    p = load_profile(str(ROOT / "profiles" / "ci.toml"))
    assert p.preset == "edge" and p.threads == [2] and set(p.archs) >= {"drift", "raw-only"}
    assert {b.kind for b in p.budgets} <= {"relative", "coverage"}   # no absolute ms on CI machines
    rel = {(a, v, b.reference) for b in p.budgets if b.kind == "relative" for a in b.archs for v in b.variants}
    for arch in ("raw-only", "drift"):   # the fastest int8 against its own fp32, and ORT int8 too
        assert (arch, ("openvino", "int8-static"), "openvino:fp32") in rel
        assert (arch, ("onnxruntime", "int8-static"), "onnxruntime:fp32") in rel
    cov = {v for b in p.budgets if b.kind == "coverage" for v in b.variants}
    assert {("onnxruntime", "int8-static"), ("openvino", "int8-static")} <= cov


def test_ci_tiny_profile_holds_int8_accuracy_on_trained_tiny():
    p = load_profile(str(ROOT / "profiles" / "ci-tiny.toml"))
    assert p.preset == "tiny" and {b.kind for b in p.budgets} <= {"accuracy", "coverage"}
    acc = {v for b in p.budgets if b.kind == "accuracy" for v in b.variants}
    assert {("onnxruntime", "int8-static"), ("openvino", "int8-static"), ("torchscript", "int8-static")} <= acc


def test_i7_profile_has_the_published_reference():
    p = load_profile(str(ROOT / "profiles" / "i7-10700.toml"))
    pub = {b.threads[0]: b for b in p.budgets if b.source == "published"}
    assert set(pub) == {1, 16} and p.preset == "paper" and p.threads == [1, 2, 4, 8, 16]
    assert p.raw["budgets"][0]["published_ms"] == 180.77 and p.raw["budgets"][1]["published_ms"] == 71.21


GOOD = """
preset = "tiny"
threads = [2]
variants = ["onnxruntime:fp32", "onnxruntime:int8-static"]
[[budgets]]
kind = "relative"
variant = "onnxruntime:int8-static"
reference = "onnxruntime:fp32"
max_ratio = 2.0
"""


@pytest.mark.parametrize("text,field", [
    (GOOD.replace('preset = "tiny"\n', ""), "preset is missing"),
    (GOOD.replace('preset = "tiny"', 'preset = "huge"'), "preset"),
    (GOOD.replace("threads = [2]", "threads = [0]"), "threads"),
    (GOOD.replace("threads = [2]", 'threads = "2"'), "threads"),
    (GOOD.replace("max_ratio = 2.0", "max_ratio = -1"), "budgets[0].max_ratio"),
    (GOOD.replace("max_ratio = 2.0", ""), "budgets[0].max_ratio is missing"),
    (GOOD.replace('kind = "relative"', 'kind = "fast"'), "budgets[0].kind"),
    (GOOD.replace('reference = "onnxruntime:fp32"', 'reference = "onnxruntime:fp16"'), "budgets[0].reference"),
    (GOOD.replace('reference = "onnxruntime:fp32"', 'reference = "torch:fp32"'), "budgets[0].reference"),
    (GOOD.replace('variant = "onnxruntime:int8-static"', 'variant = "ort"'), "budgets[0].variant"),
    (GOOD + "max_ratoi = 1\n", "budgets[0].max_ratoi"),
    (GOOD + "[measure]\nmode = \"slow\"\n", "measure.mode"),
    ("budget = 1\n" + GOOD, "budget is not a profile field"),
    (GOOD + "[[budgets]]\nkind = \"absolute\"\nvariant = \"onnxruntime:fp32\"\nthreads = 4\np50_ms = 1\n",
     "budgets[1].threads"),
    (GOOD + "[[budgets]]\nkind = \"absolute\"\nvariant = \"onnxruntime:fp32\"\n", "budgets[1].p50_ms"),
    ("preset = [", "not valid TOML"),
])
def test_malformed_profiles_exit_2_naming_the_field(text, field, tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(BadInput, match=None) as ei:
        load_profile(str(p))
    assert field in str(ei.value)
    results = tmp_path / "r.json"
    results.write_text(json.dumps({"schema_version": 1, "host": {}, "settings": {}, "results": []}))
    assert run("check", "--profile", p, "--results", results, "--reports", "") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and "bad.toml" in err[0]


def test_unknown_profile_name_exit_2(capsys):
    assert run("check", "--profile", "no-such-board") == 2
    assert "known:" in capsys.readouterr().err


def test_parse_profile_defaults():
    import tomllib
    p = parse_profile(tomllib.loads(GOOD), "x.toml")
    assert p.archs == ["raw-only", "ratio-only", "concat-fusion", "drift"] and p.batch == 1
    assert p.budgets[0].threads == [2] and p.budgets[0].metric == "p50"
