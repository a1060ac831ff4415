"""The table model's four renderings: the same numbers as text, CSV, JSON and Markdown."""

import csv
import io
import json
import math

import pytest

from palpate.explore.views.tables import (
    Cell,
    Report,
    Row,
    Table,
    combine,
    markdown_lines,
    render,
    text_table,
)


def _report() -> Report:
    rows = (
        Row("proposed", (Cell("0.800 ± 0.100", 0.8, 0.1, 3), Cell("0.2!", 0.2, None, 1, True))),
        Row("  felt nothing", (Cell("-"),), "proposed/felt nothing"),
    )
    table = Table("ap", ("policy", "+0", "+8"), rows, title="AP", notes=("a note",))
    return Report((table,), ("2 episodes",), ("! marked",))


def test_text_aligns_labels_left_and_cells_right_under_their_headers():
    lines = render(_report(), "text").splitlines()
    assert lines[:3] == ["2 episodes", "", "AP"]
    assert lines[3] == f"{'policy':<18}{'+0':>17}{'+8':>17}"
    assert lines[4] == f"{'proposed':<18}{'0.800 ± 0.100':>17}{'0.2!':>17}"
    assert lines[5].rstrip() == f"{'  felt nothing':<18}{'-':>17}"
    assert lines[6:] == ["a note", "", "! marked"]


def test_csv_is_one_row_per_cell_with_the_values_a_script_needs():
    rows = list(csv.DictReader(io.StringIO(render(_report(), "csv"))))
    assert [(r["row"], r["column"]) for r in rows] == [
        ("proposed", "+0"),
        ("proposed", "+8"),
        ("proposed/felt nothing", "+0"),
    ]
    assert float(rows[0]["mean"]) == 0.8 and float(rows[0]["std"]) == 0.1
    assert rows[1]["flag"] == "1" and rows[1]["std"] == "" and rows[2]["mean"] == ""


def test_json_keys_rows_by_column_and_writes_missing_values_as_null():
    document = json.loads(render(_report(), "json"))
    (table,) = document["tables"]
    assert table["key"] == "ap" and table["columns"] == ["policy", "+0", "+8"]
    proposed, nothing = table["rows"]
    assert proposed["cells"]["+0"] == {
        "mean": 0.8,
        "std": 0.1,
        "count": 3,
        "flag": False,
        "text": "0.800 ± 0.100",
    }
    assert nothing["row"] == "proposed/felt nothing" and nothing["label"] == "felt nothing"
    assert nothing["cells"]["+0"]["mean"] is None and "+8" not in nothing["cells"]


def test_a_nan_number_is_null_not_nan_in_json():
    cell = Cell.number(math.nan, 2)
    assert cell.text == "nan" and cell.mean is None and cell.count == 0
    table = Table("t", ("a", "b"), (Row("x", (cell,)),))
    assert (
        json.loads(render(Report((table,)), "json"))["tables"][0]["rows"][0]["cells"]["b"]["mean"]
        is None
    )


def test_markdown_pads_short_rows_and_keeps_the_title_and_notes():
    lines = render(_report(), "md").splitlines()
    assert lines[:4] == ["2 episodes", "", "**AP**", ""]
    assert lines[4:6] == ["| policy | +0 | +8 |", "|---|---|---|"]
    assert lines[6] == "| proposed | 0.800 ± 0.100 | 0.2! |"
    assert lines[7] == "| felt nothing | - |  |"
    assert lines[-3:] == ["a note", "", "! marked"]


def test_a_text_table_renders_as_the_pipe_table_of_its_cells():
    table = text_table("t", ["policy", "AP"], [["a", "0.5"], ["b", "0.7"]])
    assert markdown_lines(table) == ["| policy | AP |", "|---|---|", "| a | 0.5 |", "| b | 0.7 |"]
    assert table.cell("b", "AP").text == "0.7"
    with pytest.raises(KeyError, match="no row 'c'"):
        table.cell("c", "AP")


def test_combined_reports_keep_their_tables_and_lines_in_order():
    one, two = _report(), Report((text_table("t", ["x", "y"], [["a", "1"]]),), ("other",))
    both = combine([one, two])
    assert [t.key for t in both.tables] == ["ap", "t"] and both.table("t") is two.tables[0]
    assert both.heading == ("2 episodes", "other") and both.notes == ("! marked",)


def test_an_unknown_format_is_refused_by_name():
    with pytest.raises(ValueError, match="'xml' is not one of text, csv, json, md"):
        render(_report(), "xml")
