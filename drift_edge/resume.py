"""What an interrupted ``drift-edge run`` may keep: an export that is complete and made from the
checkpoint the run would export now.

``drift-edge run --preset edge`` takes about half an hour on two cores, most of it training and
exporting. Checkpoints already resume (a missing one is trained, a present one is used). An export
is reused only when all of these hold, so that nothing stale is ever benchmarked or reported as
the current model:

- its manifest reads and validates (:func:`drift_edge.artifacts.open_export`), and the export was
  written by this version of drift-edge;
- it was made with trained weights from a checkpoint whose sha256 equals the checkpoint file the
  run would export now;
- it holds a record for every runtime and precision the run asks for (the formats and int8
  modes), and every record that has a file verifies (size and sha256, companions included);
- every code-bearing artifact (TorchScript, ``.pt2``: drift_edge.trust) carries a valid signature
  of this installation, so that a program placed in the folder with a re-hashed manifest is
  never kept, and the run benches kept exports without allowing unsigned code.

Anything else is exported again (the old folder is replaced as usual, only once the new export is
complete). ``--fresh`` re-exports everything.
"""
from __future__ import annotations

from pathlib import Path

from .errors import BadInput


def expected_variants(formats, modes) -> set[tuple[str, str]]:
    """``{(runtime, precision)}`` an export of ``formats`` with int8 ``modes`` records (bf16
    included where OpenVINO is asked: a host without it writes a skip record)."""
    from .catalog import runtime_of_format
    want = set()
    for f in formats:
        rt = runtime_of_format(f)
        want.add((rt, "fp32"))
        if rt == "openvino":
            want.add((rt, "bf16"))
            if "static" in modes:
                want.add((rt, "int8-static"))
        elif rt in ("torchscript", "onnxruntime"):
            want |= {(rt, f"int8-{m}") for m in modes}
        elif rt in ("pt2", "executorch") and "static" in modes:
            want.add((rt, "int8-static"))
    return want


def reusable_export(folder: str | Path, checkpoint: str | Path, formats, modes) -> tuple[bool, str]:
    """``(True, why)`` when the export in ``folder`` may stand for a new export of ``checkpoint``
    (the rules of this module), else ``(False, why not)``; never raises on a bad export."""
    from .artifacts import open_export
    from .catalog import runs_code
    from .export.manifest import TOOL
    from .trust import made_here
    from .fileio import sha256_file
    folder, checkpoint = Path(folder), Path(checkpoint)
    if not (folder / "manifest.json").is_file():
        return False, "no export yet"
    if not checkpoint.is_file():
        return False, f"no checkpoint at {checkpoint}"
    try:
        export = open_export(folder)
        m = export.manifest
        if m.get("tool") != TOOL:
            return False, f"written by {m.get('tool')}, this is {TOOL}"
        if m.get("weights") != "trained":
            return False, f"its weights are {m.get('weights')}"
        if (m.get("checkpoint") or {}).get("sha256") != sha256_file(checkpoint):
            return False, f"made from another checkpoint than {checkpoint}"
        have = {r.key for r in export.records}
        missing = sorted(expected_variants(formats, modes) - have)
        if missing:
            return False, "it lacks " + ", ".join(f"{rt}:{p}" for rt, p in missing)
        for rec in export.records:
            if rec.has_file:
                export.verify(rec)
                if runs_code(rec.runtime) and not made_here(rec, export):
                    return False, (f"its {rec.runtime}:{rec.precision} artifact is code and carries no valid "
                                   "signature of this installation")
        export.checkpoint()
    except BadInput as e:
        return False, str(e).splitlines()[0]
    except OSError as e:
        return False, f"{type(e).__name__}: {e}"
    return True, f"complete, from checkpoint sha256 {sha256_file(checkpoint)[:12]}"
