"""The report's section "On the Arm target": which artifact of an export to copy to an Arm board,
the one command that benches it there, and whether a board's results are already merged in.

A runtime built for another CPU family than the one it was measured on (``catalog.BackendInfo.
target_machines``: ExecuTorch + XNNPACK targets aarch64) has its parity and retention checked
anywhere (they are arithmetic), but its latency only counts from its target: results from the
board merge into the same report (``drift-edge report --results here.json board.json``), kept per
host, and only those are ranked."""
from __future__ import annotations

from .. import catalog
from .document import Section, Table
from .formatting import fmt_pts
from .variants import MeasuredVariant


def _targets_another_cpu(runtime) -> bool:
    i = catalog.info(runtime) if isinstance(runtime, str) else None
    return bool(i is not None and i.target_machines)


def _target_runtimes(manifests: dict) -> list[str]:
    return sorted({a["runtime"] for m in manifests.values() for a in m.get("artifacts", [])
                   if _targets_another_cpu(a.get("runtime"))})


def arm_target_section(manifests: dict, variants: list[MeasuredVariant], exports_dir) -> Section | None:
    """None where no export holds an artifact built for another CPU family."""
    rts = _target_runtimes(manifests)
    if not rts:
        return None
    sec = Section("On the Arm target", anchor="arm-target")
    rows = []
    for key, m in sorted(manifests.items()):
        for a in m.get("artifacts", []):
            if a.get("runtime") not in rts or not a.get("sha256"):
                continue
            on_board = sorted({v.host for v in variants if v.runtime == a["runtime"] and v.precision == a["precision"]
                               and v.arch == m.get("arch") and v.preset == m.get("preset") and v.latency_note is None
                               and v.by_threads})
            rows.append([key, f"{m.get('_dir', key)}/{a['path']}", a["precision"], a.get("status", "-"),
                         "-" if a.get("accuracy_delta") is None else fmt_pts(100 * a["accuracy_delta"]),
                         ", ".join(on_board) or "not yet"])
    if not rows:
        return None
    root = exports_dir or "exports"
    sec.paragraphs.append(
        "These artifacts are built for an Arm CPU. Their parity and accuracy retention were checked where they "
        "were exported (arithmetic, the same on the board); a latency measured on another CPU is labelled "
        f"'{catalog.info(rts[0]).off_target}' and never ranked. Copy the export folder (the manifest, the file "
        "and its sha256 travel together) to the board and bench it there:")
    preset = sorted({m.get("preset") for m in manifests.values()})[0]
    archs = ",".join(sorted({m.get("arch") for m in manifests.values()}))
    sec.bullets += [
        f"`rsync -a {root}/{preset}/ board:drift-edge/exports/{preset}/` (each `<arch>/` holds manifest.json, "
        "model.pte, model.int8-static.pte)",
        "on the board: `pip install -c constraints-cpu.txt -e '.[executorch]'` (aarch64 wheels: torch, onnxruntime, "
        "executorch; see docs/executorch.md)",
        f"`drift-edge bench --exports exports --preset {preset} --arch {archs} --runtime {','.join(rts)} "
        "--threads 1,2,4 --json board.json`",
        f"where the time goes there: `drift-edge profile --exports exports --preset {preset} --arch {archs} "
        f"--runtime {','.join(rts)} --threads 1,2,4` (ExecuTorch's event trace, per layer)",
        "back here: `drift-edge report --results <these results> board.json` (results stay per host; the board's "
        "are ranked)"]
    sec.tables.append(Table("Artifacts to copy", ["export", "file", "precision", "status", "Δ accuracy",
                                                  "benched on the target"], rows))
    return sec
