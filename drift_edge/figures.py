"""Matplotlib figures rendered to PNG bytes without pyplot, so the caller's backend is never
changed, no window opens, and nothing leaves the process."""
from __future__ import annotations

import io


def new_figure(**kw):
    """A ``matplotlib.figure.Figure`` (constrained layout unless told otherwise)."""
    from matplotlib.figure import Figure
    kw.setdefault("layout", "constrained")
    return Figure(**kw)


def png_bytes(fig, dpi: int = 100) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", facecolor="white")
    return buf.getvalue()
