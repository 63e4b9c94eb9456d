"""The report as plain data (banners, sections of paragraphs, tables, images), rendered to
markdown and to HTML by sibling modules, so both always carry the same content.

Every string of a document is **text**: each renderer shows it as written (escaped for markdown
or HTML, line breaks flattened, control characters such as ESC made visible), whatever a name,
note or error message read from a results file or manifest holds. The one exception is a
:class:`Markup`, prose the report's own code wrote with code spans in it; table cells are always
text. Headings, table titles and banners are marked up by the renderers themselves.
"""
from __future__ import annotations

from dataclasses import dataclass, field


class Markup(str):
    r"""Prose the report's own code wrote, with the one markup a document may carry: a span between
    backticks is code (a command, a flag), shown as code in markdown and in HTML; ``\`` takes the
    next character as it is (``\``` a backtick, ``\\`` a backslash). Anything else is text.

    Values (a preset, a path, a host name) go into a Markup only through :meth:`format`, which
    escapes them, never with an f-string: a backtick in a value then neither opens nor closes a
    code span. ``Markup("run `drift-edge export --preset {p}`").format(p=preset)``."""

    def format(self, *args, **kwargs) -> Markup:
        return Markup(str.format(self, *map(_value, args), **{k: _value(v) for k, v in kwargs.items()}))

    def segments(self) -> list[tuple[bool, str]]:
        """The prose as ``(is_code, text)`` runs, escapes resolved; a backtick left open is text."""
        runs: list[tuple[bool, str]] = []
        buf: list[str] = []
        code, i = False, 0
        while i < len(self):
            c = self[i]
            if c == "\\" and i + 1 < len(self):
                buf.append(self[i + 1])
                i += 2
                continue
            if c == "`":
                runs.append((code, "".join(buf)))
                buf, code = [], not code
            else:
                buf.append(c)
            i += 1
        if code:                        # no closing backtick: what followed the opening one is text
            buf.insert(0, "`")
            code = False
            if runs and not runs[-1][0]:
                buf.insert(0, runs.pop()[1])
        runs.append((code, "".join(buf)))
        return [(k, t) for k, t in runs if t]


def _value(v):
    """A value for :meth:`Markup.format`: a number as it is (its format spec applies), a Markup as
    markup, anything else as text with its backslashes and backticks escaped."""
    if isinstance(v, Markup) or (isinstance(v, (int, float)) and not isinstance(v, bool)):
        return v
    return str(v).replace("\\", "\\\\").replace("`", "\\`")


@dataclass
class Table:
    """Plain data (title, columns, rows of strings, per-row CSS class, note), rendered the same way
    to markdown and HTML, so the two reports never disagree."""
    title: str
    columns: list[str]
    rows: list[list[str]]
    row_classes: list[str] = field(default_factory=list)
    note: str | None = None


@dataclass
class Image:
    file: str       # PNG file name inside the report folder
    caption: str


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)     # each str text, or a Markup
    bullets: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    images: list[Image] = field(default_factory=list)
    anchor: str = ""


@dataclass
class Banner:
    level: str      # "danger" | "warning" | "info"
    text: str


@dataclass
class ReportDoc:
    title: str
    subtitle: str
    banners: list[Banner] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)
