"""Count flags of bench and profile are bounded (issue #36: `bench --rounds 1000000` was accepted):
refused at parse time, exit 2, one line naming the flag and its range, before any work."""
from __future__ import annotations

import pytest

from cli_run import run
from drift_edge.bench.rounds import MAX_ROUNDS
from drift_edge.errors import BadInput


@pytest.fixture
def no_work(monkeypatch):
    def must_not_run(**kw):
        raise AssertionError("started measuring before the flags were checked")
    monkeypatch.setattr("drift_edge.bench.runner.run_bench", must_not_run)
    monkeypatch.setattr("drift_edge.profile.run_profile", must_not_run)


@pytest.mark.parametrize("argv", [
    ("bench", "--rounds", "1000000"), ("bench", "--rounds", str(MAX_ROUNDS + 1)), ("bench", "--rounds", "0"),
    ("profile", "--runs", "1000000"), ("profile", "--runs", "0"), ("bench", "--batch", "1000000")])
def test_an_unbounded_count_is_refused_at_parse_time(argv, tmp_path, no_work, capsys):
    assert run(*argv, "--exports", tmp_path, "--reports", "") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and argv[1] in err[0] and "must be an integer in 1.." in err[0]
    assert list(tmp_path.iterdir()) == []


def test_the_maximum_is_in_the_help(capsys):
    assert run("bench", "--help") == 0
    assert f"1..{MAX_ROUNDS}" in " ".join(capsys.readouterr().out.split())


def test_run_bench_itself_refuses_too_many_rounds(tmp_path, monkeypatch):
    from drift_edge.bench import child, runner

    def no_worker(*a, **k):
        raise AssertionError("a worker started")
    monkeypatch.setattr(child, "run_child", no_worker)
    with pytest.raises(BadInput, match=f"rounds must be in 1..{MAX_ROUNDS}"):
        runner.run_bench(exports=tmp_path, random_init=True, archs="raw-only", rounds=MAX_ROUNDS + 1)
