"""The signing key is used only when it is what an export made (drift_edge.trust.load_key): a
regular file (no symlink, FIFO or device), owned by the effective user, private (no group/other
permission bit), of exactly 32 bytes; anything else is refused in one line that says how to fix it
(BadInput, exit 2), and never hangs or reads without bound. DRIFT_EDGE_KEY_FILE must be absolute; a
relative XDG_CONFIG_HOME is ignored (XDG Base Directory). Issue #36."""
from __future__ import annotations

import os
import shutil
import stat
import threading
from pathlib import Path

import pytest

from cli_run import run
from drift_edge import runtime
from drift_edge.errors import BadInput
from drift_edge.trust import KEY_ENV, key_path, load_key


def bounded(fn, seconds=20):
    """``fn()`` in a daemon thread: its result or exception, or a test failure if it blocks."""
    out = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as e:  # noqa: BLE001
            out["error"] = e
    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn} blocked for {seconds} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


@pytest.fixture
def key_file(tmp_path, monkeypatch):
    path = tmp_path / "cfg" / "export.key"
    monkeypatch.setenv(KEY_ENV, str(path))
    return path


def write_key(path: Path, data: bytes = b"k" * 32, mode: int = 0o600) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_a_missing_key_is_made_private_and_then_used(key_file):
    assert load_key() is None
    key = load_key(create=True)
    assert len(key) == 32 and stat.S_IMODE(key_file.stat().st_mode) == 0o600 and load_key() == key


def test_a_symlinked_key_is_refused(key_file, tmp_path):
    real = write_key(tmp_path / "real.key")
    key_file.parent.mkdir(parents=True)
    key_file.symlink_to(real)
    with pytest.raises(BadInput, match="is a symlink.*regular file") as e:
        load_key()
    assert len(str(e.value).splitlines()) == 1
    with pytest.raises(BadInput, match="is a symlink"):
        load_key(create=True)                        # nor replaced
    assert key_file.is_symlink()


def test_a_fifo_is_refused_without_blocking(key_file):
    key_file.parent.mkdir(parents=True)
    os.mkfifo(key_file, 0o600)
    with pytest.raises(BadInput, match="is a FIFO, not a regular file"):
        bounded(load_key)
    with pytest.raises(BadInput, match="is a FIFO"):
        bounded(lambda: load_key(create=True))


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_is_refused_without_reading_it(monkeypatch):
    monkeypatch.setenv(KEY_ENV, "/dev/zero")
    with pytest.raises(BadInput, match="/dev/zero is a character device, not a regular file"):
        bounded(load_key)


def test_a_directory_is_refused(key_file):
    key_file.mkdir(parents=True)
    with pytest.raises(BadInput, match="is a directory"):
        load_key()


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602])
def test_a_key_others_can_read_or_write_is_refused_with_the_fix(key_file, mode):
    write_key(key_file, mode=mode)
    with pytest.raises(BadInput) as e:
        load_key()
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and f"chmod 600 {key_file}" in msg and f"{mode:04o}" in msg
    with pytest.raises(BadInput, match="chmod 600"):
        load_key(create=True)                        # never silently replaced
    assert key_file.read_bytes() == b"k" * 32
    os.chmod(key_file, 0o600)
    assert load_key() == b"k" * 32                   # the fix it names works


def test_a_key_of_another_user_is_refused(key_file, monkeypatch):
    write_key(key_file)
    if os.geteuid() == 0:
        os.chown(key_file, 65534, 65534)             # really another user's
    else:
        mine = os.geteuid()
        monkeypatch.setattr(os, "geteuid", lambda: mine + 1)
    with pytest.raises(BadInput, match="is owned by uid .*, not by you"):
        load_key()


@pytest.mark.parametrize("size", [0, 16, 31, 33, 4096])
def test_a_key_of_the_wrong_size_is_refused(key_file, size):
    write_key(key_file, b"x" * size)
    with pytest.raises(BadInput, match=f"holds {size} bytes, not 32"):
        load_key(create=True)


@pytest.mark.parametrize("value", ["export.key", "keys/export.key", "~/.config/drift-edge/export.key", "./k"])
def test_a_relative_key_file_is_refused(monkeypatch, tmp_path, value):
    monkeypatch.chdir(tmp_path)
    write_key(tmp_path / "export.key")               # planted in the folder drift-edge runs in
    monkeypatch.setenv(KEY_ENV, value)
    with pytest.raises(BadInput, match=f"{KEY_ENV}=.* is not an absolute path"):
        key_path()
    with pytest.raises(BadInput, match="not an absolute path"):
        load_key()


@pytest.mark.parametrize("xdg", ["relative/cfg", "~/cfg", ".", ""])
def test_a_relative_xdg_config_home_is_ignored(monkeypatch, tmp_path, xdg):
    monkeypatch.delenv(KEY_ENV)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CONFIG_HOME", xdg)
    monkeypatch.chdir(tmp_path)
    assert key_path() == tmp_path / "home" / ".config" / "drift-edge" / "export.key"
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert key_path() == tmp_path / "xdg" / "drift-edge" / "export.key"


def copied(tiny_exports, tmp_path, arch="raw-only"):
    dst = tmp_path / "exports" / "tiny" / arch
    shutil.copytree(tiny_exports / "tiny" / arch, dst)
    return dst


def test_a_readable_key_stops_code_in_one_line_and_graphs_still_load(tiny_exports, tmp_path, monkeypatch, capsys):
    """The CLI: exit 2, one line naming the fix, before any work; ONNX needs no key."""
    d = copied(tiny_exports, tmp_path)
    key = tmp_path / "shared.key"
    shutil.copyfile(os.environ[KEY_ENV], key)        # the key the exports were signed with, made readable
    os.chmod(key, 0o644)
    monkeypatch.setenv(KEY_ENV, str(key))
    assert run("bench", "--preset", "tiny", "--exports", tmp_path / "exports", "--arch", "raw-only", "--quick",
               "--threads", "1", "--reports", "") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"chmod 600 {key}" in err[0]
    assert runtime.load(d, runtime="onnxruntime", precision="fp32").runtime == "onnxruntime"
    assert runtime.load(d, runtime="torchscript", precision="fp32", allow_code=True).runtime == "torchscript"
    os.chmod(key, 0o600)
    assert runtime.load(d, runtime="torchscript", precision="fp32").runtime == "torchscript"


def test_export_refuses_a_bad_key_before_any_work(tmp_path, monkeypatch):
    from drift_edge.export import export_arch
    key = write_key(tmp_path / "k", mode=0o644)
    monkeypatch.setenv(KEY_ENV, str(key))
    with pytest.raises(BadInput, match="chmod 600"):
        export_arch("raw-only", "tiny", tmp_path / "exports", random_init=True, formats=("torchscript",), quantize="none",
                    progress=False)
    assert not (tmp_path / "exports" / "tiny" / "raw-only").exists()
