"""The report as plain data (banners, sections of paragraphs, tables, images), rendered to
markdown and to HTML by sibling modules, so both always carry the same content."""
from __future__ import annotations

from dataclasses import dataclass, field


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
    paragraphs: list[str] = field(default_factory=list)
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
