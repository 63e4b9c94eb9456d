"""A full disk while the signing key is made (drift_edge.trust.load_key) leaves no temporary file
and no short key behind (issue #36: the .tmp stayed and the export went on, unsigned): the export
stops (exit 2) in one line naming the key and ENOSPC. A home drift-edge may not write still only
leaves the code unsigned, with nothing left behind either."""
from __future__ import annotations

import errno
import os

import pytest

from cli_run import run
from drift_edge.errors import StorageError
from drift_edge.trust import KEY_ENV, load_key


@pytest.fixture
def key_file(tmp_path, monkeypatch):
    path = tmp_path / "cfg" / "export.key"
    monkeypatch.setenv(KEY_ENV, str(path))
    return path


def fail_writes_in(monkeypatch, folder, err=errno.ENOSPC, short=False):
    """``os.write`` to a file opened in ``folder`` fails with ``err`` (``short``: the first one
    writes 5 bytes, as a filling disk does, and the next fails); every other write goes through."""
    opened, calls, real_open, real_write = set(), [], os.open, os.write

    def fake_open(path, flags, *a, **k):
        fd = real_open(path, flags, *a, **k)
        if os.path.dirname(os.path.abspath(os.fspath(path))) == str(folder):
            opened.add(fd)
        return fd

    def fake_write(fd, data):
        if fd not in opened:
            return real_write(fd, data)
        calls.append(fd)
        if short and len(calls) == 1:
            return real_write(fd, bytes(data[:5]))
        raise OSError(err, os.strerror(err))
    monkeypatch.setattr(os, "open", fake_open)
    monkeypatch.setattr(os, "write", fake_write)


@pytest.mark.parametrize("short", [False, True])
def test_a_full_disk_leaves_no_temporary_file_and_no_key(key_file, monkeypatch, short):
    key_file.parent.mkdir(parents=True)
    fail_writes_in(monkeypatch, key_file.parent, short=short)
    with pytest.raises(StorageError) as e:
        load_key(create=True)
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and f"cannot write {key_file}:" in msg and "(ENOSPC)" in msg
    assert list(key_file.parent.iterdir()) == []


def test_a_home_that_cannot_be_written_leaves_nothing_either(key_file, monkeypatch):
    key_file.parent.mkdir(parents=True)
    fail_writes_in(monkeypatch, key_file.parent, err=errno.EACCES)
    assert load_key(create=True) is None                    # the export goes on, its code unsigned
    assert list(key_file.parent.iterdir()) == []


def test_an_export_on_a_full_disk_stops_with_one_line_and_leaves_nothing(key_file, tmp_path, monkeypatch, capsys):
    key_file.parent.mkdir(parents=True)
    fail_writes_in(monkeypatch, key_file.parent)
    rc = run("export", "--preset", "tiny", "--arch", "raw-only", "--random-init", "--formats", "torchscript",
             "--quantize", "none", "--out", tmp_path / "exports", "--quiet")
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert rc == 2 and f"cannot write {key_file}:" in last and "(ENOSPC)" in last and "Traceback" not in err
    assert list(key_file.parent.iterdir()) == []             # no temporary file, no key
    assert not (tmp_path / "exports" / "tiny" / "raw-only").exists()
