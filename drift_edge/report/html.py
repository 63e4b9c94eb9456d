"""Render a :class:`~drift_edge.report.document.ReportDoc` to one self-contained HTML page:
inline CSS, PNGs embedded as base64 data URIs, no scripts, no fonts, no network.

Every string of the document goes through :func:`text` (HTML-escaped, control characters made
visible); a :class:`~drift_edge.report.document.Markup`'s code spans become ``<code>``. The tags
around them are this module's own."""
from __future__ import annotations

import base64
from html import escape
from pathlib import Path

from .. import mdtable
from .document import Markup
from .document import ReportDoc
from .document import Table

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0;background:#f5f6f8;color:#1d2330}
main{max-width:1500px;margin:0 auto;padding:20px 18px 60px}
h1{margin:0 0 4px;font-size:28px}h2{margin:34px 0 10px;font-size:21px;border-bottom:2px solid #d5d9e0;padding-bottom:4px}
.sub{color:#555d6b;margin:0 0 18px}
.banner{padding:12px 16px;border-radius:6px;margin:10px 0;font-weight:600;border-left:8px solid}
.banner.danger{background:#fde4e6;border-color:#c8102e;color:#7a0916;font-size:17px}
.banner.warning{background:#fff4d6;border-color:#e0a000;color:#5c4300}
.banner.info{background:#e4efff;border-color:#3a72d8;color:#173a78}
.card{background:#fff;border-radius:8px;box-shadow:0 1px 3px rgba(0,0,0,.12);padding:12px 12px;margin:14px 0;overflow-x:auto}
.card h3{margin:0 0 8px;font-size:15px}
table{border-collapse:collapse;font-size:12px;width:100%}
th{background:#26324a;color:#fff;text-align:left;padding:5px 6px;font-weight:600;vertical-align:bottom}
td{padding:4px 6px;border-bottom:1px solid #e3e6eb;white-space:nowrap}
tr.ok td:nth-child(3){color:#11702f;font-weight:600}
tr.fail td{background:#fff0f0}tr.fail td:nth-child(3){color:#b00020;font-weight:700}
tr.noisy td{background:#fffbe8}
tr.published td{background:#f1ecfa;color:#3b2a66}
tr.meets td{background:#eaf7ee}tr.misses td{background:#fff0f0}
.note{color:#5e6676;font-size:12px;margin:6px 0 0;font-style:italic}
figure{margin:14px 0;background:#fff;border-radius:8px;box-shadow:0 1px 3px rgba(0,0,0,.12);padding:12px}
figure img{max-width:100%;height:auto;display:block;margin:0 auto}
figcaption{color:#444c5a;font-size:13px;margin-top:6px;text-align:center}
ul{margin:6px 0 6px 20px;padding:0}li{margin:3px 0}
code{background:#eef0f4;padding:1px 4px;border-radius:3px}
th.num,td.num{text-align:right}
"""


def text(s) -> str:
    """A string of the document as HTML text: escaped (quotes too, so it may fill an attribute),
    control characters shown as ``\\xNN`` (:func:`drift_edge.mdtable.printable`); a Markup's code
    spans as ``<code>``."""
    if isinstance(s, Markup):
        return "".join(f"<code>{text(t)}</code>" if is_code else text(t) for is_code, t in s.segments())
    return escape(mdtable.printable(str(s)))


def table_html(t: Table) -> str:
    """A report table as a card; numeric columns right-aligned, as in the markdown
    (:func:`drift_edge.mdtable.resolve_align`)."""
    align = mdtable.resolve_align(None, t.columns, [[str(c) for c in row] for row in t.rows])
    num = [' class="num"' if a == "r" else "" for a in align]
    head = "".join(f"<th{n}>{text(str(c))}</th>" for c, n in zip(t.columns, num))
    body = []
    for i, row in enumerate(t.rows):
        cls = t.row_classes[i] if i < len(t.row_classes) else ""
        cells = "".join(f"<td{n}>{text(str(c))}</td>" for c, n in zip(row, num))
        body.append(f'<tr class="{text(cls)}">{cells}</tr>')
    note = f'<p class="note">{text(t.note)}</p>' if t.note else ""
    return (f'<div class="card"><h3>{text(t.title)}</h3><table><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table>{note}</div>')


def data_uri(png: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(png).read_bytes()).decode("ascii")


def render_html(doc: ReportDoc, image_dir: Path) -> str:
    """``image_dir`` holds the PNGs the sections name; each is inlined as a data URI."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{text(doc.title)}</title><style>{CSS}</style></head><body><main>",
             f"<h1>{text(doc.title)}</h1>", f'<p class="sub">{text(doc.subtitle)}</p>']
    for b in doc.banners:
        parts.append(f'<div class="banner {text(b.level)}">{text(b.text)}</div>')
    for s in doc.sections:
        anchor = f' id="{text(s.anchor)}"' if s.anchor else ""
        parts.append(f"<section{anchor}><h2>{text(s.title)}</h2>")
        parts += [f"<p>{text(p)}</p>" for p in s.paragraphs]
        if s.bullets:
            parts.append("<ul>" + "".join(f"<li>{text(b)}</li>" for b in s.bullets) + "</ul>")
        parts += [table_html(t) for t in s.tables]
        for im in s.images:
            parts.append(f'<figure><img alt="{text(str(im.caption))}" src="{data_uri(Path(image_dir) / im.file)}">'
                         f"<figcaption>{text(im.caption)}</figcaption></figure>")
        parts.append("</section>")
    parts.append("</main></body></html>")
    return "\n".join(parts) + "\n"
