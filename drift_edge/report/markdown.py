"""Render a :class:`~drift_edge.report.document.ReportDoc` to GitHub-flavoured markdown."""
from __future__ import annotations

from .. import mdtable
from .document import ReportDoc
from .tables import Table


def table_md(t: Table) -> str:
    """A report table: bold title, the pipe table (numeric columns right-aligned), the note."""
    lines = [f"**{t.title}**", "", mdtable.markdown(t.columns, t.rows)]
    if t.note:
        lines += ["", f"_{t.note}_"]
    return "\n".join(lines)


def render_markdown(doc: ReportDoc) -> str:
    out = [f"# {doc.title}", "", doc.subtitle, ""]
    icons = {"danger": "**WARNING**", "warning": "**Note**", "info": "Note"}
    for b in doc.banners:
        out += [f"> {icons.get(b.level, 'Note')}: {b.text}", ""]
    for s in doc.sections:
        out += [f"## {s.title}", ""]
        for p in s.paragraphs:
            out += [p, ""]
        if s.bullets:
            out += [f"- {b}" for b in s.bullets] + [""]
        for t in s.tables:
            out += [table_md(t), ""]
        for im in s.images:
            out += [f"![{im.caption}]({im.file})", "", f"_{im.caption}_", ""]
    return "\n".join(out).rstrip() + "\n"
