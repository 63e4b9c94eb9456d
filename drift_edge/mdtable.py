"""The one table renderer: GitHub-flavoured markdown pipe tables and fixed-width console tables.

Both take the same arguments, so a table is built once (header + rows of cells) and printed
either way::

    cols = ["arch", "p50 ms", "status"]
    rows = [["drift", 1.234, "ok"], ["raw-only", 0.5, None]]
    markdown(cols, rows)             # | arch | p50 ms | status |  /  |---|---:|---|  / ...
    console(cols, rows, rule="-")    # padded columns, a dashed rule under the header

Cells are formatted with ``str`` (``None`` becomes ``missing``, "-" by default); format numbers
before passing them when the digits matter. ``align`` is one letter per column, ``l`` (left),
``r`` (right) or ``c`` (centre), e.g. ``"lrr"``, or ``None`` for automatic: a column whose every
non-missing cell reads as a number (optionally with a unit such as ``ms``, ``%``, ``x``,
``kB``) is right-aligned, any other column left-aligned.

Every cell is text, never markup: markdown cells are not padded (the rendered page aligns them),
are escaped by :func:`markdown_text` (emphasis, code, links, raw HTML and control characters shown
as written), ``|`` inside a cell is escaped and a newline becomes a space, so a cell can never
break the table or its row. Console cells have their control characters made visible
(:func:`printable`) and newlines flattened.
"""
from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

__all__ = ["ALIGNMENTS", "console", "markdown", "markdown_text", "one_line", "printable", "resolve_align"]

ALIGNMENTS = ("l", "r", "c")
_NUMBER = re.compile(r"^[-+~<>≤≥]?\s?\d[\d,_]*(\.\d+)?([eE][-+]?\d+)?"
                     r"(\s?(%|x|ms|s|B|kB|MB|GB|k|M|G|pts|GFLOP/s))?$")


#: control characters (terminal escape sequences start with ESC, \x1b): never printed as they are
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    r"""``text`` with every control character shown as ``\xNN``: a name or message from a results
    file or manifest cannot move the cursor, recolour or retitle the terminal."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


_LINE_BREAKS = re.compile(r"\r\n|[\r\n\u2028\u2029]")


def one_line(text: str) -> str:
    r"""``text`` on one line: each line break (``\n``, ``\r``, U+2028/9) a space, and every other control
    character shown as ``\xNN`` (:func:`printable`), so a value read from a file cannot start a new line
    of a console table or a markdown block."""
    return printable(_LINE_BREAKS.sub(" ", text))


#: what markdown would read as structure inside a line: a backslash, code and emphasis marks,
#: GitHub's math ``$``, raw HTML and entities, the ``](`` of a link or image, ``~`` that can strike
#: through (not a lone one between spaces, as in ``1.2 ~``), ``_`` runs not inside a word
_MD_INLINE = re.compile(r"[\\`*$<>&]|\](?=\()|~(?=\S)|(?<=\S)~|_+")
_ENTITY = {"<": "&lt;", ">": "&gt;", "&": "&amp;"}


def _md_escape(m: re.Match) -> str:
    c, s = m.group(), m.string
    if c in _ENTITY:
        return _ENTITY[c]
    if c[0] == "_":
        before = s[m.start() - 1] if m.start() else " "
        after = s[m.end()] if m.end() < len(s) else " "
        return c if before.isalnum() and after.isalnum() else "\\_" * len(c)   # snake_case stays as it is
    return "\\" + c


def markdown_text(text: str) -> str:
    """``text`` as markdown that shows it as written, on one line (:func:`one_line`): ``*``, backticks,
    ``\\``, ``$``, ``~`` and word-edge ``_`` backslash-escaped, ``<``, ``>`` and ``&`` as entities, a
    link's ``](`` broken. For values read from files (a name, an error message, a note): what the
    data says can never become emphasis, code, a link or raw HTML."""
    return _MD_INLINE.sub(_md_escape, one_line(text))


def _text(cell, missing: str) -> str:
    return missing if cell is None else one_line(str(cell))


def _is_number(text: str) -> bool:
    return bool(_NUMBER.match(text.strip()))


def resolve_align(align: str | None, columns: Sequence, rows: Sequence[Sequence[str]],
                  missing: str = "-") -> str:
    """One of ``l``/``r``/``c`` per column: ``align`` checked against the column count, or the
    automatic choice (numbers right, text left) when it is None."""
    n = len(columns)
    if align is not None:
        if len(align) != n or any(a not in ALIGNMENTS for a in align):
            raise ValueError(f"align {align!r} must be one of {'/'.join(ALIGNMENTS)} per column ({n} columns)")
        return align
    out = []
    for i in range(n):
        cells = [r[i] for r in rows if r[i].strip() not in ("", missing)]
        out.append("r" if cells and all(_is_number(c) for c in cells) else "l")
    return "".join(out)


def _cells(columns: Sequence, rows: Iterable[Sequence], missing: str) -> tuple[list[str], list[list[str]]]:
    head = [_text(c, missing) for c in columns]
    body = []
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(head):
            raise ValueError(f"row {i} has {len(row)} cells, the table has {len(head)} columns: {row!r}")
        body.append([_text(c, missing) for c in row])
    return head, body


def _md_cell(text: str) -> str:
    """A markdown cell that stays text (:func:`markdown_text`), with ``|`` escaped: it can neither end
    the cell nor, with a line break, the row."""
    return markdown_text(text).replace("|", "\\|")


_MD_RULE = {"l": "---", "r": "---:", "c": ":---:"}


def markdown(columns: Sequence, rows: Iterable[Sequence], *, align: str | None = None,
             missing: str = "-") -> str:
    """A markdown pipe table (header, alignment row, one line per row), no trailing newline."""
    head, body = _cells(columns, rows, missing)
    al = resolve_align(align, head, body, missing)
    lines = ["| " + " | ".join(_md_cell(c) for c in head) + " |",
             "|" + "|".join(_MD_RULE[a] for a in al) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def _pad(text: str, width: int, a: str) -> str:
    return text.rjust(width) if a == "r" else text.center(width) if a == "c" else text.ljust(width)


def console(columns: Sequence, rows: Iterable[Sequence], *, align: str | None = None, missing: str = "-",
            sep: str = "  ", rule: str | None = "-") -> str:
    """A fixed-width table: every column as wide as its widest cell, cells joined by ``sep``,
    a line of ``rule`` characters under the header (``None``: no rule); trailing spaces are
    stripped, no trailing newline. Cells are single-line (newlines become spaces)."""
    head, body = _cells(columns, rows, missing)
    al = resolve_align(align, head, body, missing)
    widths = [max([len(head[i])] + [len(r[i]) for r in body]) for i in range(len(head))]

    def line(cells):
        return sep.join(_pad(c, w, a) for c, w, a in zip(cells, widths, al)).rstrip()

    lines = [line(head)]
    if rule:
        lines.append(rule * len(sep.join(" " * w for w in widths)))
    lines += [line(r) for r in body]
    return "\n".join(lines)
