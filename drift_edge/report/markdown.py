"""Render a :class:`~drift_edge.report.document.ReportDoc` to GitHub-flavoured markdown."""
from __future__ import annotations

from .. import mdtable
from .document import ReportDoc
from .document import Table


def table_md(t: Table) -> str:
    """A report table: bold title, the pipe table (numeric columns right-aligned), the note."""
    lines = [f"**{text(t.title)}**", "", mdtable.markdown(t.columns, t.rows)]
    if t.note:
        lines += ["", f"_{text(t.note)}_"]
    return "\n".join(lines)


def text(s: str) -> str:
    """Prose of the report as markdown text: its own emphasis stays, but raw HTML that came from a
    results file or manifest (a name, an error message) is shown, never rendered, and control
    characters are made visible."""
    return mdtable.printable(str(s)).replace("<", "&lt;").replace(">", "&gt;")


def render_markdown(doc: ReportDoc) -> str:
    out = [f"# {text(doc.title)}", "", text(doc.subtitle), ""]
    icons = {"danger": "**WARNING**", "warning": "**Note**", "info": "Note"}
    for b in doc.banners:
        out += [f"> {icons.get(b.level, 'Note')}: {text(b.text)}", ""]
    for s in doc.sections:
        out += [f"## {text(s.title)}", ""]
        for p in s.paragraphs:
            out += [text(p), ""]
        if s.bullets:
            out += [f"- {text(b)}" for b in s.bullets] + [""]
        for t in s.tables:
            out += [table_md(t), ""]
        for im in s.images:
            out += [f"![{im.caption}]({im.file})", "", f"_{im.caption}_", ""]
    return "\n".join(out).rstrip() + "\n"
