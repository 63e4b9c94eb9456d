"""Strings read from input files (a CPU model, a skip reason, an error message, a profile name) are
text in every renderer: a markdown table keeps its columns, the HTML runs no script, no output holds
an ESC byte, and the report's own headings, titles and code spans still render (#36). A tiny
latency budget is printed with the digits that say it is not zero."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from drift_edge import mdtable
from drift_edge.check.summary import _fmt as check_fmt
from drift_edge.console import bench_table, fmt_ms, host_label, skipped_lines
from drift_edge.report import build_report
from drift_edge.report.document import Markup, ReportDoc, Section, Table
from drift_edge.report.html import render_html
from drift_edge.report.markdown import render_markdown

DATA = Path(__file__).parent / "data" / "report-hosts" / "icelake-avx512vnni.json"
HOSTILE = ["a|b", "x\ny", "**bold**", "<script>alert(1)</script>", "\x1b[31mred", "a\\|b", "`tick`"]
EVIL = " ".join(HOSTILE)


def _cells(line: str) -> int:
    """How many cells a markdown table row has, read as GitHub does: a backslash escapes the next
    character, every other ``|`` separates cells."""
    pipes, i = 0, 0
    while i < len(line):
        if line[i] == "\\":
            i += 2
            continue
        pipes += line[i] == "|"
        i += 1
    return pipes - 1


def _tables(md: str) -> list[list[str]]:
    tables, block = [], []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
        elif block:
            tables.append(block)
            block = []
    return tables


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """A report of recorded results whose host, skip reason, error and profile name are hostile."""
    root = tmp_path_factory.mktemp("hostile")
    doc = json.loads(DATA.read_text())
    doc["host"]["cpu_model"] = EVIL
    doc["skipped"][0]["reason"] = EVIL
    doc["results"][1].update(status="failed", error=EVIL, p50_ms=None, p90_ms=None)
    path = root / "hostile.json"
    path.write_text(json.dumps(doc))
    profile = {"profile": "edge " + EVIL, "latency_budget_ms": 0.0001, "accuracy_tolerance_pts": 1.0}
    out = build_report([path], None, root / "reports", "hostile", profiles=[profile])
    return {name: (out / name).read_text() for name in ("report.md", "index.html", "results.json")}


def test_every_markdown_table_row_keeps_its_columns(hostile):
    md = hostile["report.md"]
    tables = _tables(md)
    assert any("a\\|b" in line for t in tables for line in t)          # the hostile host is in the tables
    for t in tables:
        assert len({_cells(line) for line in t}) == 1, t


def test_hostile_strings_are_text_in_markdown(hostile):
    md = hostile["report.md"]
    assert "**bold**" not in md and "\\*\\*bold\\*\\*" in md           # shown as written, never bold
    assert "<script" not in md and "&lt;script&gt;" in md
    assert "`tick`" not in md and "\\`tick\\`" in md
    assert not any(line.startswith("y ") for line in md.splitlines())   # a newline in a value starts nothing
    assert "x y" in md


def test_the_html_runs_no_script_from_the_data(hostile):
    html = hostile["index.html"]
    assert "<script" not in html.lower() and "&lt;script&gt;alert(1)&lt;/script&gt;" in html


def test_no_output_holds_an_escape_byte(hostile):
    for name, body in hostile.items():
        assert "\x1b" not in body, name
    assert "\\x1b[31mred" in hostile["index.html"]          # made visible, not dropped
    assert "\\\\x1b[31mred" in hostile["report.md"]         # a backslash in markdown is escaped itself


def test_the_reports_own_headings_and_code_still_render(hostile):
    md, html = hostile["report.md"], hostile["index.html"]
    assert "\n## Recommendation\n" in md and "<h2>Recommendation</h2>" in html
    assert "**Recommended variant per profile and host**" in md
    assert "<h3>Recommended variant per profile and host</h3>" in html
    assert "> **Note**: " in md
    assert "`--robustness`" in md and "<code>--robustness</code>" in html


def test_a_tiny_budget_is_never_printed_as_zero(hostile):
    md = hostile["report.md"]
    assert "p50 ≤ 0.0001 ms" in md and "the 0.0001 ms p50 budget" in md
    assert "0.000 ms" not in md
    assert check_fmt(0.0001, "ms") == "0.0001 ms" and check_fmt(12.5, "ms") == "12.50 ms"


@pytest.mark.parametrize("x", [0.1, 0.05, 0.0099, 0.005, 0.001, 0.0001, 0.00012345, 1e-7, 1e-12, -0.0003])
def test_fmt_ms_keeps_three_significant_digits_of_a_small_time(x):
    shown = float(fmt_ms(x))
    assert shown != 0 and abs(shown - x) <= 0.01 * abs(x)


def test_fmt_ms_keeps_the_usual_digits():
    assert [fmt_ms(x) for x in (0.5, 3, 150, 0, None)] == ["0.500", "3.00", "150.0", "0.000", "—"]


def test_markup_keeps_its_code_spans_and_a_value_cannot_break_out_of_them(tmp_path):
    para = Markup("run `drift-edge export --preset {p}` on {h}, see `<arch>/`").format(p="ti`ny", h=EVIL)
    doc = ReportDoc("t", "s", sections=[Section("Section", paragraphs=[para, EVIL])])
    md, html = render_markdown(doc), render_html(doc, tmp_path)
    assert "run ``drift-edge export --preset ti`ny`` on a|b x y \\*\\*bold\\*\\*" in md
    assert "see `<arch>/`" in md                            # inside a code span: as written, no entity
    assert "<code>drift-edge export --preset ti`ny</code>" in html and "<code>&lt;arch&gt;/</code>" in html
    assert "\x1b" not in md + html and "<script" not in html and "**bold**" not in md


def test_a_paragraph_from_data_starts_no_block():
    doc = ReportDoc("t", "s", sections=[Section("S", paragraphs=["# not a heading", "1. not a list"],
                                                bullets=["- nested", "[ ] no task box"])])
    md = render_markdown(doc)
    assert "\\# not a heading" in md and "1\\. not a list" in md
    assert "- \\- nested" in md and "- \\[ ] no task box" in md


def test_table_cells_titles_and_notes_are_text():
    t = Table("title " + EVIL, ["col|a", "b"], [[v, "x"] for v in HOSTILE], note="note " + EVIL)
    md = render_markdown(ReportDoc("t", "s", sections=[Section("S", tables=[t])]))
    (table,) = _tables(md)
    assert len(table) == 2 + len(HOSTILE) and {_cells(line) for line in table} == {2}
    assert "\x1b" not in md and "<script" not in md and "**bold**" not in md
    assert mdtable.markdown_text("snake_case stays") == "snake_case stays"


def test_console_lines_hold_no_escape_byte_and_no_line_break_from_data():
    doc = json.loads(DATA.read_text())
    doc["host"]["cpu_model"] = EVIL
    doc["results"][0]["latency_note"] = "built for aarch64\nFAKE LINE \x1b[2J"
    out = bench_table(doc)
    assert "\x1b" not in out and not any(line.startswith(("FAKE", "y ")) for line in out.splitlines())
    # header, rule, one line per record, the host line, the legend and the one OFF-TARGET note
    assert len(out.splitlines()) == 2 + len(doc["results"]) + 3
    assert "\x1b" not in host_label(doc["host"]) and "\n" not in host_label(doc["host"])
    (line,) = skipped_lines([("tiny", "drift", "openvino", "bf16", EVIL)])
    assert "\x1b" not in line and "\n" not in line and "\\x1b[31mred" in line
