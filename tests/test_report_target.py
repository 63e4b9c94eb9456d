"""The report's "On the Arm target": which file to copy to a board and the command that benches it
there, shown only where an export holds an artifact built for another CPU family."""
from __future__ import annotations

import json

from drift_edge.report import build_report
from builders import bench_for, with_pte




def test_report_says_what_to_copy_to_the_board(tiny_exports, tmp_path):
    exports = with_pte(tiny_exports, tmp_path)
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(exports)))
    d = build_report([bench], exports, tmp_path / "reports", "arm")
    md = (d / "report.md").read_text()
    assert "## On the Arm target" in md
    assert "model.int8-static.pte" in md and "not yet" in md
    assert "--runtime executorch" in md and "board.json" in md
    assert "`drift-edge profile --exports exports --preset tiny" in md     # where the time goes on the board


def test_no_arm_section_without_an_arm_artifact(tiny_exports, tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(bench_for(tiny_exports)))
    d = build_report([bench], tiny_exports, tmp_path / "reports", "x86")
    assert "On the Arm target" not in (d / "report.md").read_text()
