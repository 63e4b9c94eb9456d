"""Two `drift-edge run` writing the same exports or reports would time each other and replace each
other's files (issue #36: both exited 0). A run holds a lock (fileio.try_lock, an flock released
with the process) in its export root and its reports root; a second run is refused at once (exit
2, one line naming the holder's pid and what to do) and writes nothing."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from cli_run import run
from drift_edge.commands.run import RUN_LOCK
from drift_edge.fileio import try_lock


def tree(root):
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None) for p in root.rglob("*")}


@pytest.fixture
def no_work(monkeypatch):
    """Any export is work the refused run must not start (and ends the test quickly if it does)."""
    def export_arch(*a, **k):
        raise AssertionError("the second run started exporting")
    monkeypatch.setattr("drift_edge.export.export_arch", export_arch)


def run_tiny(tmp_path, *extra):
    return run("run", "--preset", "tiny", "--arch", "raw-only", "--random-init", "--latency-study", "none",
               "--exports", tmp_path / "exports", "--reports", tmp_path / "reports", *extra)


@pytest.mark.parametrize("where", ["exports", "reports"])
def test_a_second_run_is_refused_at_once_and_writes_nothing(where, tmp_path, no_work, capsys):
    held, _ = try_lock(tmp_path / where / RUN_LOCK)        # the first run, as far as the lock goes
    try:
        before = tree(tmp_path)
        assert run_tiny(tmp_path) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"pid {os.getpid()}" in err[0] and "another `drift-edge run`" in err[0]
        assert str(tmp_path / where) in err[0] and "--exports" in err[0] and "--reports" in err[0]
        assert tree(tmp_path) == before                     # no folder, no lock file of the other root
    finally:
        held.close()


def test_the_lock_of_a_killed_run_is_free_again(tmp_path, no_work, capsys):
    lock = tmp_path / "exports" / RUN_LOCK
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from drift_edge.fileio import try_lock; f, _ = try_lock(sys.argv[1]); "
        "assert f is not None; print('held', flush=True); time.sleep(600)"), str(lock)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert run_tiny(tmp_path) == 2
        assert f"pid {holder.pid}" in capsys.readouterr().err
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(30)
    deadline = time.monotonic() + 30
    while (got := try_lock(lock))[0] is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert got[0] is not None                               # released by the process's death, nothing to clean
    got[0].close()


def test_a_run_takes_the_lock_and_gives_it_back(tmp_path, monkeypatch):
    seen = {}

    def pipeline(args, v):
        seen["exports"] = try_lock(tmp_path / "exports" / RUN_LOCK)[1]
        seen["reports"] = try_lock(tmp_path / "reports" / RUN_LOCK)[1]
        return 0
    monkeypatch.setattr("drift_edge.commands.run._pipeline", pipeline)
    assert run_tiny(tmp_path) == 0
    assert seen == {"exports": str(os.getpid()), "reports": str(os.getpid())}   # held while the run works
    for where in ("exports", "reports"):
        f, _ = try_lock(tmp_path / where / RUN_LOCK)
        assert f is not None                                # and released when it ends
        f.close()


def test_a_symlinked_lock_file_is_refused_and_its_target_untouched(tmp_path, no_work):
    target = tmp_path / "precious.txt"
    target.write_text("keep me\n")
    (tmp_path / "exports").mkdir()
    (tmp_path / "exports" / RUN_LOCK).symlink_to(target)
    assert run_tiny(tmp_path) == 2
    assert target.read_text() == "keep me\n"
