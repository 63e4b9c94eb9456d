"""A report that fails while it writes (a full disk) leaves nothing behind: not its staging folder,
not the folders above it that it made (issue #36: an empty reports folder stayed), and says so in
one line naming the report's own file, never a temporary path (exit 2)."""
from __future__ import annotations

import errno
import json
import shutil

import pytest

from cli_run import run
from builders import REPORT_ARCHS as ARCHS
from builders import report_bench_doc


@pytest.fixture(scope="module")
def bench(tiny_exports, tmp_path_factory):
    root = tmp_path_factory.mktemp("report-full-disk")
    for arch in ARCHS:
        shutil.copytree(tiny_exports / "tiny" / arch, root / "exports" / "tiny" / arch)
    (root / "bench.json").write_text(json.dumps(report_bench_doc(root / "exports")))
    return root


@pytest.fixture
def full_disk(monkeypatch):
    def write(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))
    monkeypatch.setattr("drift_edge.report.build.atomic_write_text", write)


def report(bench, out):
    return run("report", "--results", bench / "bench.json", "--exports", bench / "exports", "--out", out,
               "--name", "full")


@pytest.mark.parametrize("out", ["new/reports", "."])
def test_a_report_on_a_full_disk_leaves_no_folder_it_made(bench, tmp_path, full_disk, capsys, out):
    (tmp_path / "mine.txt").write_text("not drift-edge's")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert report(bench, tmp_path / out) == 2
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device (ENOSPC)" in err[0]
    assert f"cannot write {tmp_path / out / 'full' / 'report.md'}: " in err[0]
    assert "staging" not in err[0] and ".tmp" not in err[0]


def test_a_report_on_a_full_disk_keeps_the_report_in_place(bench, tmp_path, capsys, monkeypatch):
    assert report(bench, tmp_path / "reports") == 0
    kept = (tmp_path / "reports" / "full" / "report.md").read_text()

    def write(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))
    monkeypatch.setattr("drift_edge.report.build.atomic_write_text", write)
    assert report(bench, tmp_path / "reports") == 2
    assert (tmp_path / "reports" / "full" / "report.md").read_text() == kept
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["full"]
