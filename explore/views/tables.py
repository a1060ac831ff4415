"""One model of a results table, rendered as fixed-width text, CSV, JSON or Markdown.

Every table the commands print is built once as a `Report` of `Table` rows of `Cell` values;
the four renderers read the same numbers, so a script's JSON and the printed text cannot differ.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = [
    "TABLE_FORMATS",
    "Cell",
    "Report",
    "Row",
    "Table",
    "combine",
    "markdown_lines",
    "render",
    "render_csv",
    "render_json",
    "render_markdown",
    "render_text",
    "text_table",
]

TABLE_FORMATS = ("text", "csv", "json", "md")


@dataclass(frozen=True)
class Cell:
    """One value as printed and as a script reads it.

    Attributes:
        text: The cell as the text table prints it (``0.412 ± 0.031!``, ``-``, ``n/a``).
        mean: The value (the mean over episodes when there are several); None when absent.
        std: Sample standard deviation over episodes (None for a single value).
        count: How many values the mean is of (0 when absent; 1 for a single value).
        flag: Whether the cell is marked ``!`` (no better than its no-information reference).
    """

    text: str
    mean: float | None = None
    std: float | None = None
    count: int = 0
    flag: bool = False

    @staticmethod
    def label(text: str) -> Cell:
        """A cell that is text only (a range of press counts, a verdict)."""
        return Cell(text)

    @staticmethod
    def number(value: float, digits: int, fmt: str = "f") -> Cell:
        """One value printed with ``digits`` decimals (``fmt`` ``"%"`` prints a share)."""
        text = f"{value:.{digits}{fmt}}"
        return Cell(text, _finite(value), None, 0 if math.isnan(value) else 1)

    def as_dict(self) -> dict[str, object]:
        """The cell as JSON-ready values (NaN as None)."""
        return {
            "mean": self.mean,
            "std": self.std,
            "count": self.count,
            "flag": self.flag,
            "text": self.text,
        }


def _finite(value: float | None) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


@dataclass(frozen=True)
class Row:
    """One row: its printed label, the key a script selects it by, and its cells."""

    label: str
    cells: tuple[Cell, ...]
    key: str = ""

    @property
    def name(self) -> str:
        """The key, or the label when the row has none."""
        return self.key or self.label.strip()


@dataclass(frozen=True)
class Table:
    """A titled grid: a label column then value columns, with notes below it.

    Attributes:
        key: What a script selects the table by (``summary``, ``checkpoints/ap_clusters``).
        columns: The headers, the label column's first.
        rows: The rows; a row may have fewer cells than columns (the rest are blank).
        title: Printed above the header (None for none).
        notes: Lines printed right below the rows (legends, a base-rate line).
        label_width: Text width of the label column (left-aligned).
        widths: Text width of each value column (right-aligned); every column ``cell_width``
            when empty.
        cell_width: Width of a value column not in ``widths``.
        rule: Whether the text header is underlined with dashes.
        separator: Text between the label and each value cell.
    """

    key: str
    columns: tuple[str, ...]
    rows: tuple[Row, ...]
    title: str | None = None
    notes: tuple[str, ...] = ()
    label_width: int = 18
    widths: tuple[int, ...] = ()
    cell_width: int = 17
    rule: bool = False
    separator: str = ""

    def width(self, index: int) -> int:
        """Text width of value column ``index``."""
        return self.widths[index] if index < len(self.widths) else self.cell_width

    def cell(self, row: str, column: str) -> Cell:
        """The cell of the row keyed ``row`` under the header ``column``."""
        at = self.columns.index(column) - 1
        for candidate in self.rows:
            if candidate.name == row:
                return candidate.cells[at]
        raise KeyError(f"no row {row!r} in table {self.key!r}")


@dataclass(frozen=True)
class Report:
    """Tables printed together: a heading, the tables (blank lines between), closing notes."""

    tables: tuple[Table, ...]
    heading: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    def table(self, key: str) -> Table:
        """The table keyed ``key``."""
        for table in self.tables:
            if table.key == key:
                return table
        raise KeyError(f"no table {key!r}")


def text_table(key: str, columns: Sequence[str], rows: Sequence[Sequence[str]]) -> Table:
    """A table of already formatted cells (the first of each row its label)."""
    return Table(key, tuple(columns), tuple(Row(r[0], tuple(Cell(c) for c in r[1:])) for r in rows))


def markdown_lines(table: Table) -> list[str]:
    """``table`` alone as Markdown lines (what BENCHMARKS.md's generated sections hold)."""
    return render_markdown(Report((table,))).splitlines()


def combine(reports: Sequence[Report]) -> Report:
    """Several reports as one (their headings, tables and notes in order)."""
    return Report(
        tuple(t for r in reports for t in r.tables),
        tuple(line for r in reports for line in r.heading),
        tuple(line for r in reports for line in r.notes),
    )


def _text_table(table: Table) -> list[str]:
    header = f"{table.columns[0]:<{table.label_width}}" + "".join(
        f"{table.separator}{name:>{table.width(i)}}" for i, name in enumerate(table.columns[1:])
    )
    lines = [] if table.title is None else [table.title]
    lines.append(header)
    if table.rule:
        lines.append("-" * len(header))
    for row in table.rows:
        cells = "".join(
            f"{table.separator}{cell.text:>{table.width(i)}}" for i, cell in enumerate(row.cells)
        )
        lines.append(f"{row.label:<{table.label_width}}{cells}")
    return lines + list(table.notes)


def render_text(report: Report) -> str:
    """The fixed-width text the commands print."""
    return _joined(report, _text_table)


def _joined(report: Report, table_lines: Callable[[Table], list[str]]) -> str:
    """The heading, each table's lines (a blank line between), then the notes."""
    lines = list(report.heading)
    for table in report.tables:
        if lines:
            lines.append("")
        lines += table_lines(table)
    if report.notes:
        lines += ["", *report.notes]
    return "\n".join(lines)


def render_csv(report: Report) -> str:
    """Every cell as one tidy row: ``table,row,column,mean,std,count,flag,text``.

    One row per cell keeps several tables (of different columns) in one file that pandas reads
    and pivots; ``mean`` is empty where the cell has no value.
    """
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["table", "row", "column", "mean", "std", "count", "flag", "text"])
    for table in report.tables:
        for row in table.rows:
            for column, cell in zip(table.columns[1:], row.cells, strict=False):
                writer.writerow(
                    [
                        table.key,
                        row.name,
                        column,
                        "" if cell.mean is None else repr(cell.mean),
                        "" if cell.std is None else repr(cell.std),
                        cell.count,
                        int(cell.flag),
                        cell.text,
                    ]
                )
    return out.getvalue().rstrip("\n")


def _table_dict(table: Table) -> dict[str, object]:
    return {
        "key": table.key,
        "title": table.title,
        "columns": list(table.columns),
        "rows": [
            {
                "row": row.name,
                "label": row.label.strip(),
                "cells": {
                    column: cell.as_dict()
                    for column, cell in zip(table.columns[1:], row.cells, strict=False)
                },
            }
            for row in table.rows
        ],
        "notes": list(table.notes),
    }


def render_json(report: Report) -> str:
    """The report as JSON: heading, tables (rows keyed by column header), notes; NaN is null."""
    document: dict[str, object] = {
        "heading": list(report.heading),
        "tables": [_table_dict(t) for t in report.tables],
        "notes": list(report.notes),
    }
    return json.dumps(document, indent=1, ensure_ascii=False)


def _pipe_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _markdown_of(table: Table) -> list[str]:
    rows = []
    for row in table.rows:
        texts = [c.text for c in row.cells]
        rows.append([row.label.strip(), *texts, *[""] * (len(table.columns) - 1 - len(texts))])
    lines = [] if table.title is None else [f"**{table.title}**", ""]
    lines += _pipe_table(table.columns, rows)
    return lines + (["", *table.notes] if table.notes else [])


def render_markdown(report: Report) -> str:
    """The report as Markdown: paragraphs for the heading and notes, a pipe table per table."""
    return _joined(report, _markdown_of)


_RENDERERS = {
    "text": render_text,
    "csv": render_csv,
    "json": render_json,
    "md": render_markdown,
}


def render(report: Report, fmt: str) -> str:
    """``report`` in ``fmt`` (one of `TABLE_FORMATS`)."""
    if fmt not in _RENDERERS:
        raise ValueError(f"table format {fmt!r} is not one of {', '.join(TABLE_FORMATS)}")
    return _RENDERERS[fmt](report)
