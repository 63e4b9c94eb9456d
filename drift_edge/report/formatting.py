"""How the report writes a number: milliseconds, percentages, shares, points, bytes, ratios and
status labels, one way everywhere ("—" where there is nothing)."""
from __future__ import annotations

from ..console import fmt_ms
from .merge import STATUS_LABEL

__all__ = ["fmt_bytes", "fmt_ms", "fmt_num", "fmt_pct", "fmt_pts", "fmt_share", "fmt_x", "status_label"]


def fmt_pct(x, digits: int = 1) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{100 * x:.{digits}f} %"


def fmt_share(x) -> str:
    if not isinstance(x, (int, float)):
        return "—"
    if 0 < x < 0.01:
        return f"{100 * x:.2f} %"
    return f"{100 * x:.0f} %"


def fmt_pts(x) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{100 * x:+.2f} pts"


def fmt_bytes(n) -> str:
    if not isinstance(n, (int, float)):
        return "—"
    for unit, div in (("MB", 1e6), ("kB", 1e3)):
        if n >= div:
            return f"{n / div:.2f} {unit}"
    return f"{int(n)} B"


def fmt_num(x, digits: int = 1) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{x:.{digits}f}"


def status_label(s: str) -> str:
    return STATUS_LABEL.get(s, s)


def fmt_x(x) -> str:
    return "—" if not isinstance(x, (int, float)) else f"{x:.2f}x"
