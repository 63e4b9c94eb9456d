"""The one table renderer: markdown pipe tables and fixed-width console tables."""
import pytest

from drift_edge.mdtable import console, markdown, resolve_align

COLS = ["arch", "p50 ms", "status"]
ROWS = [["drift", "1.234", "ok"], ["raw-only", "12.5", None]]


def test_markdown_has_header_alignment_row_and_one_line_per_row():
    assert markdown(COLS, ROWS).splitlines() == [
        "| arch | p50 ms | status |",
        "|---|---:|---|",
        "| drift | 1.234 | ok |",
        "| raw-only | 12.5 | - |",
    ]


def test_explicit_alignment_left_right_centre():
    assert markdown(["a", "b", "c"], [[1, 2, 3]], align="lrc").splitlines()[1] == "|---|---:|:---:|"
    assert console(["a", "bbb", "ccccc"], [["x", "y", "z"]], align="lrc", rule=None).splitlines()[1] == \
        "x    y    z"
    with pytest.raises(ValueError, match="per column"):
        markdown(["a", "b"], [[1, 2]], align="l")
    with pytest.raises(ValueError, match="per column"):
        markdown(["a"], [[1]], align="x")


def test_automatic_alignment_puts_numbers_with_units_right_and_text_left():
    rows = [["12.5 kB", "97 %", "3.40x", "1,234", "-0.5 ms", "n/a", "1.2 / 3.4"],
            ["8 kB", "-", "1x", "12", "+2 ms", "7", "2 / 3"]]
    assert resolve_align(None, list("abcdefg"), rows) == "rrrrrll"
    assert resolve_align(None, ["empty"], [["-"], [""]]) == "l"          # nothing to judge: text


def test_markdown_cells_cannot_break_the_table():
    md = markdown(["a|b", "c"], [["x|y", "two\nlines"]])
    assert md.splitlines() == ["| a\\|b | c |", "|---|---|", "| x\\|y | two lines |"]


def test_console_pads_columns_to_the_widest_cell_under_a_rule():
    out = console(COLS, ROWS, missing="")
    assert out.splitlines() == [
        "arch      p50 ms  status",
        "------------------------",
        "drift      1.234  ok",
        "raw-only    12.5",
    ]
    assert console(["x"], [], rule="=").splitlines() == ["x", "="]


def test_rows_must_have_one_cell_per_column():
    for render in (markdown, console):
        with pytest.raises(ValueError, match="row 1 has 1 cells, the table has 3 columns"):
            render(COLS, [ROWS[0], ["lonely"]])
