"""Render a :class:`~drift_edge.report.document.ReportDoc` to GitHub-flavoured markdown.

The one place the document's strings become markdown (:func:`text`): a plain string is text,
escaped so that nothing a results file or manifest holds becomes structure; a
:class:`~drift_edge.report.document.Markup` keeps its code spans. Headings, bold table titles,
banner labels and image links are this module's own markup."""
from __future__ import annotations

import re
from urllib.parse import quote

from .. import mdtable
from .document import Markup
from .document import ReportDoc
from .document import Table

#: what starts a block at the head of a line: a heading, quote, list item, task box or setext line
_BLOCK_START = re.compile(r"[#>+=\-\[]|\d{1,9}[.)](?=\s|$)")
_CLOSING_HASHES = re.compile(r"(?<=\s)#+$")     # a heading's closing sequence would be dropped


def table_md(t: Table) -> str:
    """A report table: bold title, the pipe table (numeric columns right-aligned), the note."""
    lines = [f"**{text(t.title)}**", "", mdtable.markdown(t.columns, t.rows)]
    if t.note:
        lines += ["", f"_{text(t.note)}_"]
    return "\n".join(lines)


def _code(s: str) -> str:
    """A code span holding ``s`` as it is: a fence longer than any backtick run in it."""
    s = mdtable.one_line(s)
    fence = "`" * (max((len(r) for r in re.findall("`+", s)), default=0) + 1)
    pad = " " if s[:1] == "`" or s[-1:] == "`" or (s[:1] == " " and s[-1:] == " ") else ""
    return f"{fence}{pad}{s}{pad}{fence}"


def text(s: str) -> str:
    """A string of the document as one line of markdown that shows it as written
    (:func:`drift_edge.mdtable.markdown_text`: no emphasis, code, link, raw HTML, control character or
    line break of its own), starting no block (heading, list, quote); a Markup's code spans stay code."""
    if isinstance(s, Markup):
        out = "".join(_code(t) if is_code else mdtable.markdown_text(t) for is_code, t in s.segments())
    else:
        out = mdtable.markdown_text(str(s))
    out = _CLOSING_HASHES.sub(lambda m: "\\" + m.group(), out.strip())
    m = _BLOCK_START.match(out)
    return out[:m.end() - 1] + "\\" + out[m.end() - 1:] if m else out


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
            out += [f"![{text(im.caption)}]({quote(im.file)})", "", f"_{text(im.caption)}_", ""]
    return "\n".join(out).rstrip() + "\n"
