"""Records that cross seams (DESIGN.md section 4): one shape per kind, built in one place.

For now: the manifest record of an artifact the host cannot build or run (OpenVINO bf16 on a
host without bf16, a ``.pt2`` without a C++ compiler, a runtime that does not install). It has
every field of a built record, with nothing measured, so consumers read it like any other and
report it as skipped (with its reason), never as failed.
"""
from __future__ import annotations

#: fields a skipped record leaves empty: nothing was built, measured or judged
_EMPTY = ("sha256", "bytes", "parity", "accuracy", "f1", "accuracy_delta", "top1_agreement", "logit_cosine",
          "int8_mac_share")


def skipped_artifact(path: str, runtime: str, precision: str, reason: str, **extra) -> dict:
    """``status: "skipped"`` with ``reason``; ``extra`` adds runtime-specific fields."""
    return {"path": path, "runtime": runtime, "precision": precision, **{k: None for k in _EMPTY},
            "status": "skipped", "reason": reason, **extra}
