"""Hostile and careless inputs: every command answers with the exit code the README promises
(0 ok, 1 a check failed, 2 bad input with one line on stderr, 3 a bug with its traceback,
130 interrupted), refuses before it does any work, and never deletes what it did not write."""
import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import save as st_save

from drift_edge import fileio
from drift_edge.bench.schema import require_valid_results, validate_results
from drift_edge.checkpoint import load_checkpoint, save_checkpoint
from drift_edge.commands._common import float_range, int_range, non_negative_float, positive_int
from drift_edge.errors import BadInput, CheckFailed
from drift_edge.fileio import MARKER, check_output_dir, replace_dir, staging_dir
from drift_edge.models import create_model

from builders import one_error_line, record, results_doc
from cli_run import run

ROOT = Path(__file__).resolve().parent.parent




def tree(folder: Path) -> dict:
    """Every file under ``folder`` (hidden ones too) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------- fixtures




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
max_ratio = 0.9
"""


@pytest.fixture
def profile(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(PROFILE)
    return p


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def user_folder(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("years of work")
    (d / "data").mkdir()
    (d / "data" / "field.csv").write_text("a,b\n1,2\n")
    return d


# ------------------------------------------------------------------------------- exit codes
def test_a_check_that_holds_exits_0_and_a_broken_budget_exits_1(profile, tmp_path, capsys):
    good = write_json(tmp_path / "r.json", results_doc())
    assert run("check", "--profile", profile, "--results", good, "--reports", "") == 0
    slow = results_doc(record(), record(precision="int8-static", p50_ms=3.9, round_p50_ms=[3.9, 3.9, 3.9],
                                        round_p90_ms=[4.2, 4.2, 4.2]))
    assert run("check", "--profile", profile, "--results", write_json(tmp_path / "s.json", slow),
               "--reports", "") == 1
    assert "int8/fp32" in capsys.readouterr().err


def test_an_internal_error_exits_3_with_traceback_and_asks_for_a_report(monkeypatch, capsys):
    import drift_edge.commands.models as models_cmd

    def bug(*a, **k):
        raise ZeroDivisionError("division by zero deep inside")
    monkeypatch.setattr(models_cmd, "model_record", bug)
    assert run("models", "--preset", "tiny") == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError" in err
    assert "bug" in err.splitlines()[-1] and "report" in err.splitlines()[-1]


def test_a_plain_value_error_inside_the_library_is_a_bug_not_bad_input(monkeypatch, capsys):
    import drift_edge.commands.models as models_cmd

    def bug(*a, **k):
        raise ValueError("operands could not be broadcast together")
    monkeypatch.setattr(models_cmd, "model_record", bug)
    assert run("models", "--preset", "tiny") == 3
    assert "Traceback" in capsys.readouterr().err


def test_a_crash_never_reads_as_a_failed_check(monkeypatch, profile, tmp_path, capsys):
    import drift_edge.check as check_mod

    def bug(*a, **k):
        raise TypeError("'<' not supported between instances of 'str' and 'float'")
    monkeypatch.setattr(check_mod, "check", bug)
    assert run("check", "--profile", profile, "--results", write_json(tmp_path / "r.json", results_doc()),
               "--reports", "") == 3


def test_ctrl_c_exits_130(monkeypatch, capsys):
    import drift_edge.commands.models as models_cmd

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(models_cmd, "model_record", interrupted)
    assert run("models", "--preset", "tiny") == 130
    assert "interrupted" in one_error_line(capsys)


def test_check_failed_maps_to_its_own_exit_code(monkeypatch, capsys):
    import drift_edge.commands.models as models_cmd

    def failed(*a, **k):
        raise CheckFailed("budget x broken")
    monkeypatch.setattr(models_cmd, "model_record", failed)
    assert run("models", "--preset", "tiny") == CheckFailed.exit_code == 1


@pytest.mark.parametrize("exc, words", [
    (NotADirectoryError(20, "Not a directory", "afile/x.json"), ["afile/x.json", "not a folder"]),
    (FileNotFoundError(2, "No such file or directory", "gone.json"), ["gone.json", "no such file"]),
    (IsADirectoryError(21, "Is a directory", "somedir"), ["somedir", "is a folder"]),
    (FileExistsError(17, "File exists", "afile"), ["afile", "already exists"]),
    (PermissionError(13, "Permission denied", "/root/x"), ["/root/x", "permission denied"]),
    (OSError(30, "Read-only file system", "/ro/out.json"), ["/ro/out.json", "Read-only"]),
])
def test_os_errors_of_a_bad_path_exit_2_naming_the_path(monkeypatch, capsys, exc, words):
    import drift_edge.commands.models as models_cmd

    def raise_it(*a, **k):
        raise exc
    monkeypatch.setattr(models_cmd, "model_record", raise_it)
    assert run("models", "--preset", "tiny") == 2
    line = one_error_line(capsys)
    for w in words:
        assert w in line


def test_usage_errors_exit_2_with_one_line_pointing_at_help(capsys):
    assert run("models", "--no-such-flag") == 2
    line = one_error_line(capsys)
    assert "--no-such-flag" in line and "--help" in line


def test_models_json_under_a_file_exits_2_before_any_work(tmp_path, capsys):
    (tmp_path / "afile").write_text("keep")
    assert run("models", "--preset", "tiny", "--json", tmp_path / "afile" / "x.json") == 2
    line = one_error_line(capsys)
    assert "afile" in line and "not a folder" in line
    assert (tmp_path / "afile").read_text() == "keep"


# ------------------------------------------------------------------------------- flags
@pytest.mark.parametrize("argv, words", [
    (["--lr", "inf"], ["--lr", "finite"]),
    (["--lr", "nan"], ["--lr", "finite"]),
    (["--lr", "0"], ["--lr"]),
    (["--lr", "-1e-3"], ["--lr"]),
    (["--lr", "fast"], ["--lr", "not a number"]),
    (["--margin", "nan"], ["--margin", "finite"]),
    (["--margin", "0"], ["--margin"]),
    (["--contrastive-lambda", "inf"], ["--contrastive-lambda"]),
    (["--contrastive-lambda", "-1"], ["--contrastive-lambda"]),
    (["--epochs", "0"], ["--epochs"]),
    (["--batch-size", "1"], ["--batch-size"]),
    (["--n-samples", "0"], ["--n-samples"]),
    (["--n-samples", "1000000000"], ["--n-samples"]),
    (["--seeds", "1,1"], ["--seeds"]),
])
def test_train_refuses_bad_hyper_parameters_before_any_work(tmp_path, capsys, argv, words):
    out = tmp_path / "ck"
    assert run("train", "--preset", "tiny", "--arch", "raw-only", "--out", out, *argv) == 2
    line = one_error_line(capsys)
    for w in words:
        assert w in line
    assert not out.exists()


@pytest.mark.parametrize("setting", [{"lr": math.inf}, {"lr": math.nan}, {"lr": 0.0}, {"margin": math.nan},
                                     {"margin": -1.0}, {"contrastive_lambda": math.inf}, {"epochs": 0},
                                     {"batch_size": 1}, {"patience": 0}, {"epochs": 2.5}, {"lr": True}])
def test_training_recipe_refuses_non_finite_and_out_of_range_settings(setting):
    from drift_edge.train import recipe_for
    with pytest.raises(BadInput, match=next(iter(setting))):
        recipe_for("drift", **setting)


def test_argparse_types_refuse_zero_nan_and_inf():
    p = argparse.ArgumentParser()
    p.add_argument("--rounds", type=positive_int)
    p.add_argument("--margin", type=non_negative_float)
    p.add_argument("--n", type=int_range(1, 10))
    p.add_argument("--x", type=float_range(0, 1, lo_open=True))
    assert p.parse_args(["--rounds", "3", "--margin", "0", "--n", "10", "--x", "1"]).rounds == 3
    for bad in (["--rounds", "0"], ["--rounds", "-2"], ["--rounds", "1.5"], ["--margin", "nan"],
                ["--margin", "-0.1"], ["--margin", "inf"], ["--n", "11"], ["--x", "0"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)


def test_explain_refuses_zero_samples(tmp_path, capsys):
    assert run("explain", "--checkpoint", tmp_path / "x.safetensors", "--n", "0") == 2
    assert "--n" in one_error_line(capsys)


# ------------------------------------------------------------------------------- results documents
@pytest.mark.parametrize("change, field", [
    ({"p50_ms": "fast"}, "p50_ms"),
    ({"arch": ["drift", "raw-only"]}, "arch"),
    ({"p50_ms": -5}, "p50_ms"),
    ({"p90_ms": float("nan")}, "p90_ms"),
    ({"mean_ms": float("inf")}, "mean_ms"),
    ({"threads": 0}, "threads"),
    ({"threads": 10 ** 9}, "threads"),
    ({"threads": "2"}, "threads"),
    ({"batch": True}, "batch"),
    ({"runtime": {"name": "onnxruntime"}}, "runtime"),
    ({"precision": None}, "precision"),
    ({"round_p50_ms": 4.0}, "round_p50_ms"),
    ({"round_p50_ms": [4.0, "x"]}, "round_p50_ms"),
    ({"n_runs": -1}, "n_runs"),
    ({"noisy": "no"}, "noisy"),
    ({"accuracy_delta": "-0.1"}, "accuracy_delta"),
])
def test_check_refuses_a_results_document_with_wrong_types_or_values(profile, tmp_path, capsys, change, field):
    doc = results_doc()
    doc["results"][0].update(change)
    res = write_json(tmp_path / "r.json", doc)
    reports = tmp_path / "reports"
    assert run("check", "--profile", profile, "--results", res, "--reports", reports) == 2
    line = one_error_line(capsys)
    non_finite = any(isinstance(v, float) and v != v or v in (float("inf"), float("-inf")) for v in change.values())
    if non_finite:       # refused by the reader: standard JSON has no NaN or Infinity
        assert "is not a number JSON allows" in line and "r.json" in line
    else:
        assert f"results[0].{field}" in line and "r.json" in line
    assert not reports.exists()


@pytest.mark.parametrize("change, field", [
    ({"arch": ["drift"]}, "arch"),
    ({"p50_ms": "fast"}, "p50_ms"),
    ({"threads": -2}, "threads"),
])
def test_report_refuses_a_results_document_with_wrong_types(tmp_path, capsys, change, field):
    doc = results_doc()
    doc["results"][1].update(change)
    res = write_json(tmp_path / "r.json", doc)
    out = tmp_path / "reports"
    assert run("report", "--results", res, "--out", out, "--name", "x") == 2
    assert f"results[1].{field}" in one_error_line(capsys)
    assert not out.exists()


def test_validate_results_accepts_the_schema_and_partial_files_for_merging():
    assert validate_results(results_doc()) == []
    partial = {"schema_version": 1, "host": {"cpu_model": "x"},
               "results": [{"arch": "drift", "runtime": "torch", "precision": "fp32", "threads": 1, "p50_ms": None}]}
    assert validate_results(partial, complete=False) == []
    errs = validate_results(partial)
    assert any("host.isa missing" in e for e in errs) and any("results[0].p90_ms missing" in e for e in errs)
    with pytest.raises(BadInput, match="more problem"):
        require_valid_results(partial, "r.json")
    assert validate_results([1, 2]) == ["results: not a JSON object"]


# ------------------------------------------------------------------------------- profiles
@pytest.mark.parametrize("text, field", [
    ("preset = \"tiny\"\nthreads = [2]\nvariants = [\"onnxruntime:fp32\"]\nbudgets = []\n", "at least one"),
    (PROFILE.replace("max_ratio = 0.9", "max_ratio = nan"), "budgets[0].max_ratio"),
    (PROFILE.replace("max_ratio = 0.9", "max_ratio = inf"), "budgets[0].max_ratio"),
    (PROFILE.replace("max_ratio = 0.9", "max_ratio = -0.5"), "budgets[0].max_ratio"),
    (PROFILE + "[[budgets]]\nkind = \"absolute\"\nvariant = \"onnxruntime:fp32\"\np50_ms = nan\n", "budgets[1].p50_ms"),
    (PROFILE + "[[budgets]]\nkind = \"absolute\"\nvariant = \"onnxruntime:fp32\"\np90_ms = -inf\n",
     "budgets[1].p90_ms"),
    (PROFILE + "[[budgets]]\nkind = \"absolute\"\nvariant = \"onnxruntime:fp32\"\np50_ms = 1\npublished_ms = -3\n",
     "budgets[1].published_ms"),
    (PROFILE + "[[budgets]]\nkind = \"accuracy\"\nvariant = \"onnxruntime:int8-static\"\nmax_drop_pts = nan\n",
     "budgets[1].max_drop_pts"),
    (PROFILE.replace("threads = [2]", "threads = [100000]"), "threads"),
    (PROFILE.replace("archs = [\"drift\"]", "archs = [\"drift\"]\nbatch = 0"), "batch"),
    (PROFILE.replace("archs = [\"drift\"]", "archs = [\"drift\"]\ndescription = 3"), "description"),
    (PROFILE + "[measure]\nmin_s = inf\n", "measure.min_s"),
    (PROFILE + "[measure]\nnoisy_cv = nan\n", "measure.noisy_cv"),
    (PROFILE + "[measure]\nrounds = 0\n", "measure.rounds"),
    (PROFILE + "[measure]\nmode = [\"quick\"]\n", "measure.mode"),
    (PROFILE.replace("name = \"int8/fp32\"", "name = 7"), "budgets[0].name"),
])
def test_check_refuses_a_profile_with_no_budgets_or_bad_numbers(tmp_path, capsys, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    res = write_json(tmp_path / "r.json", results_doc())
    assert run("check", "--profile", p, "--results", res, "--reports", tmp_path / "reports") == 2
    line = one_error_line(capsys)
    assert field in line and "bad.toml" in line
    assert not (tmp_path / "reports").exists()


def test_builtin_profiles_load_by_name_from_any_folder(tmp_path, monkeypatch):
    from drift_edge.profiles import PROFILE_DIR, load_profile
    monkeypatch.chdir(tmp_path)
    p = load_profile("ci")
    assert p.name == "ci" and p.path.resolve().parent == PROFILE_DIR.resolve()
    assert PROFILE_DIR.parent.name == "drift_edge"                  # package data, not the checkout
    assert (ROOT / "profiles" / "ci.toml").resolve() == (PROFILE_DIR / "ci.toml").resolve()


def test_pyproject_declares_tomli_for_python_before_3_11():
    import tomllib
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.replace(" ", "").startswith("tomli>=2;python_version<") and "3.11" in d for d in deps)


@pytest.mark.slow
def test_the_wheel_ships_the_builtin_profiles(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    shutil.copytree(ROOT / "drift_edge", src / "drift_edge", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", ".",
                        "-w", str(tmp_path / "whl")], cwd=src, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = (tmp_path / "whl").glob("drift_edge-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.name for p in (ROOT / "drift_edge" / "profile_data").glob("*.toml"))
    assert "ci.toml" in shipped
    for n in shipped:
        assert f"drift_edge/profile_data/{n}" in names


# ------------------------------------------------------------------------------- checkpoints
def fake_checkpoint(path: Path, *, meta_edit=None, raw_meta=None, arch="raw-only") -> Path:
    """A checkpoint of an untrained tiny model, its header metadata edited (or replaced) at will."""
    model = create_model(arch, "tiny")
    save_checkpoint(path, model, weights="random-init", train_info={"data": "synthetic", "n_samples": 96,
                                                                    "data_seed": 42})
    if meta_edit is None and raw_meta is None:
        return path
    from safetensors import safe_open
    with safe_open(str(path), framework="pt") as f:
        meta = json.loads(f.metadata()["drift_edge"])
        state = {k: f.get_tensor(k) for k in f.keys()}
    if meta_edit is not None:
        meta_edit(meta)
    text = raw_meta if raw_meta is not None else json.dumps(meta)
    path.write_bytes(st_save(state, metadata={"drift_edge": text}))
    return path


def _set(*keys, value):
    def edit(meta):
        d = meta
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return edit


@pytest.mark.parametrize("kw, words", [
    ({"raw_meta": "[1, 2, 3]"}, ["metadata must be a JSON object"]),
    ({"raw_meta": "\"just a string\""}, ["metadata must be a JSON object"]),
    ({"meta_edit": _set("train_info", "n_samples", value=1e9)}, ["train_info.n_samples"]),
    ({"meta_edit": _set("train_info", "n_samples", value=10 ** 9)}, ["train_info.n_samples"]),
    ({"meta_edit": _set("train_info", "data_seed", value="abc")}, ["train_info.data_seed"]),
    ({"meta_edit": _set("train_info", value=[])}, ["train_info must be an object"]),
    ({"meta_edit": _set("config", value="drift")}, ["config must be an object"]),
    ({"meta_edit": _set("config", "input_size", value=[100000, 100000])}, ["config.input_size"]),
    ({"meta_edit": _set("config", "num_classes", value=10 ** 6)}, ["config.num_classes"]),
    ({"meta_edit": _set("config", "backbone", "width", value=4096)}, ["at least", "parameters"]),
    ({"meta_edit": _set("config", "band_std", value=[0.0] * 6)}, ["config.band_std"]),
    ({"meta_edit": _set("weights", value={"trained": True})}, ["weights"]),
])
def test_evaluate_refuses_a_hostile_checkpoint_header_before_any_work(tmp_path, capsys, kw, words):
    ck = fake_checkpoint(tmp_path / "m.safetensors", **kw)
    out = tmp_path / "eval.json"
    assert run("evaluate", "--checkpoint", ck, "--json", out) == 2
    line = one_error_line(capsys)
    for w in words:
        assert w in line
    assert "m.safetensors" in line and not out.exists()


def test_a_clean_fake_checkpoint_loads():
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        model, meta = load_checkpoint(fake_checkpoint(Path(d) / "ok.safetensors", arch="drift"))
    assert model.config.arch == "drift" and meta["weights"] == "random-init"


# ------------------------------------------------------------------------------- data sets
def _npz(path: Path, n=12, y=None, **extra) -> Path:
    rng = np.random.default_rng(0)
    X = rng.integers(1, 60000, (n, 32, 32, 6)).astype(np.uint16)
    y = np.arange(n) % 2 if y is None else y
    seqs = np.array([f"q{i // 2}" for i in range(n)])
    np.savez(path, X=X, y=y, sequences=seqs, **extra)
    return path


@pytest.mark.parametrize("make, words", [
    (lambda p: _npz(p, y=np.zeros((12, 2), np.int64)), ["1-D"]),
    (lambda p: _npz(p, n=0, y=np.zeros(0, np.int64)), ["empty"]),
    (lambda p: _npz(p, y=np.zeros(12, np.int64)), ["at least two classes"]),
    (lambda p: _npz(p, y=(np.arange(12) % 2).astype(np.float32)), ["integer class indices"]),
    (lambda p: _npz(p, class_names=np.array([["a", "b"]])), ["class_names"]),
    (lambda p: _npz(p, class_names=np.array(["a", "a"])), ["class_names"]),
])
def test_train_refuses_a_malformed_npz_dataset_with_one_line(tmp_path, capsys, make, words):
    ds = make(tmp_path / "ds.npz")
    out = tmp_path / "ck"
    assert run("train", "--preset", "tiny", "--arch", "raw-only", "--data", ds, "--out", out, "--epochs", "1",
               "--no-progress") == 2
    line = one_error_line(capsys)
    for w in words:
        assert w in line
    assert "ds.npz" in line and not out.exists()


def test_split_refuses_two_dimensional_labels():
    from drift_edge.data.splits import stratified_group_split
    with pytest.raises(BadInput, match="1-D"):
        stratified_group_split(np.zeros((4, 2), np.int64), np.array(list("aabb")))


def test_synthetic_dataset_size_is_bounded():
    from drift_edge.data import check_n_samples
    from drift_edge.models import make_config
    cfg = make_config("drift", "paper")
    assert check_n_samples(160, cfg) == 160
    with pytest.raises(BadInput, match="GiB"):
        check_n_samples(100_000, cfg)
    for bad in (0, -1, 2.5, True, 10 ** 9):
        with pytest.raises(BadInput):
            check_n_samples(bad)


# ------------------------------------------------------------------------------- run validates first
@pytest.fixture
def no_work(monkeypatch):
    """Any export or bench is a test failure: validation must come first."""
    import drift_edge.bench.runner as runner
    import drift_edge.export as export

    def must_not_run(*a, **k):
        raise AssertionError("run started working before validating its flags")
    monkeypatch.setattr(export, "export_arch", must_not_run)
    monkeypatch.setattr(runner, "run_bench", must_not_run)


@pytest.fixture
def run_dirs(tmp_path):
    e, r = tmp_path / "exports", tmp_path / "reports"
    (e / "tiny" / "drift").mkdir(parents=True)
    (e / "tiny" / "drift" / "manifest.json").write_text(json.dumps({"tool": "drift-edge 0.1.0", "arch": "drift"}))
    r.mkdir()
    (r / "latest-bench.json").write_text("{\"previous\": true}")
    return e, r


@pytest.mark.parametrize("argv, words", [
    (["--profiles", "nosuch"], ["nosuch", "known:"]),
    (["--robustness-samples", "0"], ["--robustness-samples"]),
    (["--latency-budget-ms", "nan"], ["--latency-budget-ms"]),
    (["--latency-budget-ms", "0"], ["--latency-budget-ms"]),
    (["--accuracy-tolerance", "inf"], ["--accuracy-tolerance"]),
    (["--threads", "0"], ["--threads"]),
    (["--threads", "two"], ["--threads"]),
    (["--quantize", "fp8"], ["fp8"]),
    (["--arch", "resnet"], ["resnet"]),
    (["--data", "no/such/captures"], ["--data"]),
])
def test_run_refuses_bad_flags_before_export_or_bench_overwrite_anything(run_dirs, no_work, capsys, argv, words):
    e, r = run_dirs
    before = (tree(e), tree(r))
    assert run("run", "--arch", "drift", "--random-init", "--exports", e, "--reports", r, *argv) == 2
    line = one_error_line(capsys)
    for w in words:
        assert w in line
    assert (tree(e), tree(r)) == before


def test_run_refuses_an_export_folder_it_did_not_write_before_any_work(run_dirs, no_work, capsys):
    e, r = run_dirs
    mine = e / "tiny" / "raw-only"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert run("run", "--arch", "raw-only,drift", "--random-init", "--exports", e, "--reports", r) == 2
    line = one_error_line(capsys)
    assert "raw-only" in line and "not written by drift-edge" in line and "--force" in line
    assert (mine / "notes.txt").read_text() == "mine"


def test_run_refuses_a_reports_path_that_is_a_file(tmp_path, no_work, capsys):
    (tmp_path / "reports").write_text("a file")
    assert run("run", "--arch", "drift", "--random-init", "--exports", tmp_path / "e",
               "--reports", tmp_path / "reports") == 2
    assert "--reports" in one_error_line(capsys)
    assert (tmp_path / "reports").read_text() == "a file" and not (tmp_path / "e").exists()


def test_run_on_paper_without_checkpoints_stops_before_exporting(tmp_path, no_work, capsys):
    assert run("run", "--preset", "paper", "--arch", "raw-only,drift", "--exports", tmp_path / "e",
               "--reports", tmp_path / "r", "--checkpoints-root", tmp_path / "none") == 2
    line = one_error_line(capsys)
    assert "no checkpoint" in line and "--random-init" in line
    assert not (tmp_path / "e").exists() and not (tmp_path / "r").exists()


# ------------------------------------------------------------------------------- never delete
@pytest.fixture
def ckpt(tmp_path_factory):
    return fake_checkpoint(tmp_path_factory.mktemp("ck") / "raw-only.safetensors")


def test_explain_refuses_to_replace_a_folder_it_did_not_write(ckpt, user_folder, capsys):
    before = tree(user_folder)
    assert run("explain", "--checkpoint", ckpt, "--n", "1", "--out", user_folder) == 2
    line = one_error_line(capsys)
    assert "not written by drift-edge" in line and "--force" in line and "--out" in line
    assert tree(user_folder) == before
    assert sorted(p.name for p in user_folder.parent.iterdir()) == ["mine"]      # no staging left


def test_explain_never_renames_or_deletes_a_file_given_as_out_even_with_force(ckpt, tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("precious")
    for extra in ([], ["--force"]):
        assert run("explain", "--checkpoint", ckpt, "--n", "1", "--out", f, *extra) == 2
        assert "is a file" in one_error_line(capsys)
    assert f.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]          # no hidden .notes.txt.old-PID


def test_explain_replaces_its_own_output_and_a_forced_folder(ckpt, user_folder, tmp_path, capsys):
    out = tmp_path / "cams"
    assert run("explain", "--checkpoint", ckpt, "--n", "1", "--out", out) == 0
    assert (out / "gradcam_000.png").is_file() and (out / MARKER).is_file()
    assert json.loads((out / MARKER).read_text())["kind"] == "explain"
    assert run("explain", "--checkpoint", ckpt, "--n", "2", "--out", out) == 0       # ours: replaced
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".png") == ["gradcam_000.png", "gradcam_001.png"]
    assert run("explain", "--checkpoint", ckpt, "--n", "1", "--out", user_folder, "--force") == 0
    assert not (user_folder / "thesis.tex").exists() and (user_folder / "gradcam_000.png").is_file()
    assert not [p for p in tmp_path.iterdir() if ".staging-" in p.name or ".old-" in p.name]


def test_report_refuses_to_replace_a_folder_of_the_users_files(tmp_path, monkeypatch, user_folder, capsys):
    res = write_json(tmp_path / "r.json", results_doc())
    monkeypatch.chdir(tmp_path)
    before = tree(user_folder)
    assert run("report", "--results", res, "--out", ".", "--name", user_folder.name) == 2
    line = one_error_line(capsys)
    assert "not written by drift-edge" in line and "--force" in line
    assert tree(user_folder) == before


def test_report_refuses_a_name_that_is_a_file_even_with_force(tmp_path, capsys):
    res = write_json(tmp_path / "r.json", results_doc())
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x").write_text("keep")
    assert run("report", "--results", res, "--out", tmp_path / "out", "--name", "x", "--force") == 2
    assert "is a file" in one_error_line(capsys)
    assert (tmp_path / "out" / "x").read_text() == "keep"


def test_report_replaces_a_report_it_wrote_earlier(tmp_path, capsys):
    res = write_json(tmp_path / "r.json", results_doc())
    out = tmp_path / "reports"
    assert run("report", "--results", res, "--out", out, "--name", "r1") == 0
    first = (out / "r1" / MARKER).read_text()
    assert json.loads(first)["kind"] == "report"
    assert run("report", "--results", res, "--out", out, "--name", "r1") == 0
    assert (out / "r1" / "index.html").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["r1"]


# ------------------------------------------------------------------------------- fileio rules
def _staged(final: Path, content="new") -> Path:
    s = staging_dir(final)
    (s / "out.txt").write_text(content)
    return s


def test_replace_dir_refuses_an_unmarked_folder_and_keeps_both_sides(tmp_path, user_folder):
    stage = _staged(user_folder)
    before = tree(user_folder)
    with pytest.raises(BadInput, match="--force"):
        replace_dir(stage, user_folder)
    assert tree(user_folder) == before and (stage / "out.txt").is_file()      # the caller removes the stage
    replace_dir(stage, user_folder, force=True)
    assert (user_folder / "out.txt").read_text() == "new" and not (user_folder / "thesis.tex").exists()


def test_replace_dir_never_deletes_a_file_even_with_force(tmp_path):
    f = tmp_path / "final"
    f.write_text("a file")
    stage = _staged(f)
    for force in (False, True):
        with pytest.raises(BadInput, match="is a file"):
            replace_dir(stage, f, force=force)
    assert f.read_text() == "a file"


def test_replace_dir_accepts_its_own_output_a_legacy_export_and_an_empty_folder(tmp_path):
    ours = tmp_path / "ours"
    replace_dir(_staged(ours, "1"), ours)
    replace_dir(_staged(ours, "2"), ours)
    assert (ours / "out.txt").read_text() == "2"
    legacy = tmp_path / "legacy-export"
    legacy.mkdir()
    (legacy / "manifest.json").write_text(json.dumps({"tool": "drift-edge 0.0.9", "arch": "drift"}))
    (legacy / "model.onnx").write_bytes(b"x")
    check_output_dir(legacy)
    replace_dir(_staged(legacy), legacy)
    assert (legacy / "out.txt").is_file() and not (legacy / "model.onnx").exists()
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "manifest.json").write_text(json.dumps({"tool": "other-tool"}))
    with pytest.raises(BadInput):
        check_output_dir(foreign)
    empty = tmp_path / "empty"
    empty.mkdir()
    replace_dir(_staged(empty), empty)
    assert (empty / "out.txt").is_file()


def test_check_output_dir_refuses_the_current_folder_and_a_link(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for bad in (".", "..", str(tmp_path)):
        with pytest.raises(BadInput, match="current folder"):
            check_output_dir(bad, force=True)
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(BadInput, match="symbolic link"):
        check_output_dir(tmp_path / "link", force=True)
    (tmp_path / "f").write_text("x")
    with pytest.raises(BadInput, match="is a file, not a folder"):
        check_output_dir(tmp_path / "f" / "sub")


def test_replace_dir_keeps_the_old_folder_when_the_swap_fails(tmp_path, monkeypatch):
    final = tmp_path / "out"
    replace_dir(_staged(final, "old"), final)
    stage = _staged(final, "new")
    real = os.replace
    calls = {"n": 0}

    def flaky(src, dst):
        calls["n"] += 1
        if calls["n"] == 2:                       # the staging -> final move
            raise OSError(28, "No space left on device")
        return real(src, dst)
    monkeypatch.setattr(fileio.os, "replace", flaky)
    with pytest.raises(OSError):
        replace_dir(stage, final)
    monkeypatch.setattr(fileio.os, "replace", real)
    assert (final / "out.txt").read_text() == "old"


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_staging_dir_marks_itself_and_removes_only_stale_staging_of_its_own(tmp_path):
    final = tmp_path / "out"
    dead = _dead_pid()
    stale = tmp_path / ".out.staging-dead"
    stale.mkdir()
    (stale / "half.onnx").write_bytes(b"half")
    (stale / MARKER).write_text(json.dumps({**fileio._marker_doc("export"), "pid": dead}))
    stale_old = tmp_path / f".out.old-{dead}"
    stale_old.mkdir()
    (stale_old / MARKER).write_text(json.dumps(fileio._marker_doc("export")))
    alive = tmp_path / ".out.staging-alive"
    alive.mkdir()
    (alive / MARKER).write_text(json.dumps({**fileio._marker_doc("export"), "pid": os.getppid()}))
    unmarked = tmp_path / ".out.staging-unmarked"
    unmarked.mkdir()
    (unmarked / "file").write_text("not ours to judge")
    elsewhere = tmp_path / ".out.staging-otherhost"
    elsewhere.mkdir()
    (elsewhere / MARKER).write_text(json.dumps({**fileio._marker_doc("export"), "pid": dead, "host": "elsewhere"}))
    other = tmp_path / ".other.staging-dead"
    other.mkdir()
    (other / MARKER).write_text(json.dumps({**fileio._marker_doc("export"), "pid": dead}))

    stage = staging_dir(final, kind="export")
    m = json.loads((stage / MARKER).read_text())
    assert m["tool"] == "drift-edge" and m["kind"] == "export" and m["pid"] == os.getpid() and m["created"]
    assert not stale.exists() and not stale_old.exists()
    assert alive.exists() and unmarked.exists() and elsewhere.exists() and other.exists()
