"""Markdown tables of the study reports (report.md)."""

from __future__ import annotations

__all__ = ["markdown_table"]


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """The lines of a Markdown table: the header row, the rule, one line per row.

    Every row must have as many cells as the header (ValueError otherwise).
    """
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"a row of {len(row)} cells in a table of {len(header)} columns")
        out.append("| " + " | ".join(row) + " |")
    return out
