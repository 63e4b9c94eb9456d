"""A full or failing disk during an export is never a variant's failure nor a reason to try another
exporter: the export stops (exit 2) naming the path and the errno, and the export in place is left
as it was. An export that could not build a variant never replaces one that has it."""
from __future__ import annotations

import errno
import hashlib
import os
import shutil

import pytest

from cli_run import run
from drift_edge.errors import storage_error
from drift_edge.fileio import atomic_write_bytes

ENOSPC = OSError(errno.ENOSPC, "No space left on device")


def tree(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    assert run("export", "--preset", "tiny", "--arch", "raw-only", "--random-init", "--quantize", "static",
               "--ort-activation", "uint8", "--out", out, "--quiet") == 0
    return out


@pytest.fixture
def in_place(good, tmp_path):
    """A copy of a complete export, the one a failing export must leave as it was."""
    out = tmp_path / "exports"
    shutil.copytree(good, out)
    return out, tree(out)


def export_again(out, *extra):
    return run("export", "--preset", "tiny", "--arch", "raw-only", "--random-init", "--quantize", "static",
               "--ort-activation", "uint8", "--out", out, "--quiet", *extra)


def assert_untouched(out, before):
    assert tree(out) == before
    assert not [p for p in out.rglob("*") if ".staging-" in p.name]


@pytest.mark.slow   # two exports
def test_a_full_disk_while_saving_an_int8_variant_stops_the_export(in_place, monkeypatch, capsys):
    out, before = in_place

    def full(qmodel, example, final, metadata):
        raise OSError(errno.ENOSPC, "No space left on device", str(final))
    monkeypatch.setattr("drift_edge.backends.torchscript.quantize.save_torchscript", full)
    assert export_again(out) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "No space left on device (ENOSPC)" in err and ".tmp" not in err and "staging" not in err
    assert f"cannot write {out / 'tiny' / 'raw-only' / 'model.int8-static.ts'}:" in err
    assert_untouched(out, before)


@pytest.mark.slow
def test_a_wrapped_disk_error_is_no_reason_to_fall_back_to_the_legacy_exporter(in_place, monkeypatch, capsys):
    out, before = in_place

    def dynamo_fails(*a, **k):
        raise RuntimeError("Failed to save model: [Errno 28] No space left on device")
    monkeypatch.setattr("drift_edge.backends.onnxruntime.export._export_dynamo", dynamo_fails)
    legacy = []
    monkeypatch.setattr("drift_edge.backends.onnxruntime.export._export_legacy", lambda *a, **k: legacy.append(1))
    assert export_again(out) == 2
    assert legacy == [] and "ENOSPC" in capsys.readouterr().err
    assert_untouched(out, before)


@pytest.mark.slow
def test_an_export_missing_a_variant_never_replaces_one_that_has_it(in_place, monkeypatch, capsys):
    out, before = in_place

    def broken(*a, **k):
        raise RuntimeError("the int8 builder broke")
    monkeypatch.setattr("drift_edge.backends.onnxruntime.variants.build_variant", broken)
    assert export_again(out) == 3
    err = capsys.readouterr().err
    assert "not replaced" in err and "the int8 builder broke" in err
    assert_untouched(out, before)


def test_an_atomic_write_names_the_file_meant_not_its_temp_file(tmp_path, monkeypatch):
    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError) as e:
        atomic_write_bytes(tmp_path / "manifest.json", b"{}")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "manifest.json")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc, found", [
    (ENOSPC, True),
    (OSError(errno.EIO, "Input/output error"), True),
    (RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed: No space left on device"), True),
    (OSError(errno.ENOENT, "No such file or directory"), False),
    (ValueError("shapes do not match"), False),
])
def test_storage_failures_are_found_behind_whatever_a_library_wraps_them_in(exc, found):
    try:
        try:
            raise exc
        except Exception as inner:
            raise RuntimeError("the exporter failed") from inner
    except RuntimeError as outer:
        assert (storage_error(outer) is not None) is found
