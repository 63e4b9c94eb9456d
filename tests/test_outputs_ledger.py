"""An existing file at an output path is replaced only when drift-edge wrote it here and nobody
changed it since (drift_edge.outputs, the ledger), never because its content looks like ours."""
import json

import pytest

from cli_run import run
from drift_edge import outputs

HAND_PROFILE = 'name = "mine"\npreset = "edge"\nthreads = [2]\n[[budgets]]\nkind = "relative"\n'
FOREIGN = {
    "a hand-written profile": ("mine.toml", HAND_PROFILE),
    "another tool's JSON with a schema_version": ("other.json", json.dumps({"schema_version": 1, "tool": "x"})),
    "a JSON that says it is drift-edge's": ("forged.json", json.dumps({"tool": "drift-edge", "schema_version": 1})),
    "a text file": ("notes.txt", "my notes\n"),
}


@pytest.mark.parametrize("case", list(FOREIGN))
def test_a_file_drift_edge_did_not_write_is_never_replaced(tmp_path, capsys, case):
    name, text = FOREIGN[case]
    mine = tmp_path / name
    mine.write_text(text)
    assert run("models", "--preset", "tiny", "--json", mine) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was not written by drift-edge" in err[0] and str(mine) in err[0]
    assert mine.read_text() == text


def test_a_file_drift_edge_wrote_is_replaced_on_the_next_run(tmp_path):
    out = tmp_path / "models.json"
    assert run("models", "--preset", "tiny", "--json", out) == 0
    assert outputs.ours(out)
    assert run("models", "--preset", "tiny", "--json", out) == 0


def test_a_file_drift_edge_wrote_and_the_user_then_edited_is_theirs(tmp_path, capsys):
    out = tmp_path / "models.json"
    assert run("models", "--preset", "tiny", "--json", out) == 0
    out.write_text(out.read_text().replace("raw-only", "raw-only (my note)"))
    edited = out.read_text()
    assert run("models", "--preset", "tiny", "--json", out) == 2
    assert "was not written by drift-edge" in capsys.readouterr().err and out.read_text() == edited


def test_a_symlink_at_an_output_path_is_not_followed_into_a_file_it_names(tmp_path, capsys):
    target = tmp_path / "target.txt"
    target.write_text("keep me\n")
    link = tmp_path / "out.json"
    link.symlink_to(target)
    assert run("models", "--preset", "tiny", "--json", link) == 2
    assert target.read_text() == "keep me\n"


def test_only_files_approved_as_outputs_enter_the_ledger(tmp_path):
    from drift_edge.fileio import atomic_write_json
    p = atomic_write_json(tmp_path / "internal.json", {"a": 1})     # no check_output_file: not an output
    assert not outputs.ours(p)


def test_an_unreadable_or_hostile_ledger_means_nothing_is_ours(tmp_path, monkeypatch):
    monkeypatch.setenv("DRIFT_EDGE_KEY_FILE", str(tmp_path / "cfg" / "export.key"))
    out = tmp_path / "o.json"
    out.write_text("{}")
    (tmp_path / "cfg").mkdir()
    outputs.ledger_path().write_text(json.dumps({"files": [1, 2]}))
    assert not outputs.ours(out)
    outputs.ledger_path().write_text("not json")
    assert not outputs.ours(out)


@pytest.mark.parametrize("make", ["fifo", "device"])
def test_a_fifo_or_device_given_as_results_or_profile_is_refused_at_once(tmp_path, capsys, make):
    import os
    if make == "fifo":
        path = tmp_path / "results.json"
        os.mkfifo(path)                      # no writer: an open for reading without O_NONBLOCK would block
    else:
        path = "/dev/zero"
    assert run("check", "--profile", "ci", "--results", path, "--reports", "") == 2
    assert "not a regular file" in capsys.readouterr().err
    assert run("check", "--profile", path, "--results", path, "--reports", "") == 2
    assert "not a regular file" in capsys.readouterr().err
