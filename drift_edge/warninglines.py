"""Warnings caught during an export or a quantisation, as the short lines a record keeps."""
from __future__ import annotations


def warning_lines(caught, limit: int = 10) -> list[str]:
    """``Category: first line of the message`` (at most 200 characters) for each distinct warning
    in ``caught`` (from ``warnings.catch_warnings(record=True)``), in order, at most ``limit``."""
    seen: list[str] = []
    for w in caught:
        msg = str(w.message).strip()
        line = f"{w.category.__name__}: {msg.splitlines()[0][:200] if msg else ''}"
        if line not in seen:
            seen.append(line)
    return seen[:limit]
