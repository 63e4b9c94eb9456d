import json

import pytest
from cli_run import run


def test_models_json(tmp_path, capsys):
    out = tmp_path / "m.json"
    assert run("models", "--preset", "tiny", "--json", str(out)) == 0
    data = json.loads(out.read_text())
    assert [r["arch"] for r in data["records"]] == ["raw-only", "ratio-only", "concat-fusion", "drift"]
    for r in data["records"]:
        assert r["params"] > 0 and r["gflops"] > 0
    assert "drift" in capsys.readouterr().out


@pytest.mark.parametrize("argv,needle", [
    (["models", "--preset", "huge"], "valid presets: edge, paper, tiny"),
    (["models", "--preset", "tiny", "--arch", "resnet"], "valid: raw-only"),
])
def test_bad_names_exit_2(argv, needle, capsys):
    assert run(*argv) == 2
    assert needle in capsys.readouterr().err


def test_help_for_every_subcommand(capsys):
    from drift_edge.cli import _commands
    for mod in _commands():
        assert run(mod.NAME, "--help") == 0
    assert run() == 2
