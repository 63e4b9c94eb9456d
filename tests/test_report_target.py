"""The report's "On the Arm target": which file to copy to a board and the command that benches it
there, shown only where an export holds an artifact built for another CPU family."""
from __future__ import annotations

import hashlib
import json
import shutil

from drift_edge.report import build_report
from tests.test_profile import _bench_for


def _with_pte(tiny_exports, tmp_path):
    """A copy of the tiny DRIFT export with an int8 .pte record (its bytes stand in for a real
    .pte: the report reads the manifest, it runs nothing)."""
    exports = tmp_path / "exports"
    shutil.copytree(tiny_exports / "tiny" / "drift", exports / "tiny" / "drift")
    folder = exports / "tiny" / "drift"
    data = b"PTE stand-in"
    (folder / "model.int8-static.pte").write_bytes(data)
    man = json.loads((folder / "manifest.json").read_text())
    man["artifacts"].append({"path": "model.int8-static.pte", "runtime": "executorch", "precision": "int8-static",
                             "status": "ok", "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
                             "accuracy_delta": -0.0025, "int8_mac_share": 1.0})
    (folder / "manifest.json").write_text(json.dumps(man))
    return exports


def test_report_says_what_to_copy_to_the_board(tiny_exports, tmp_path):
    exports = _with_pte(tiny_exports, tmp_path)
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(_bench_for(exports)))
    d = build_report([bench], exports, tmp_path / "reports", "arm")
    md = (d / "report.md").read_text()
    assert "## On the Arm target" in md
    assert "model.int8-static.pte" in md and "not yet" in md
    assert "--runtime executorch" in md and "board.json" in md
    assert "`drift-edge profile --exports exports --preset tiny" in md     # where the time goes on the board


def test_no_arm_section_without_an_arm_artifact(tiny_exports, tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(_bench_for(tiny_exports)))
    d = build_report([bench], tiny_exports, tmp_path / "reports", "x86")
    assert "On the Arm target" not in (d / "report.md").read_text()
