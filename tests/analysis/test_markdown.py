"""Markdown tables of the reports: the layout GitHub-flavoured Markdown expects."""

from __future__ import annotations

import pytest

from cpm_model.core.markdown import markdown_table


def test_header_rule_and_rows():
    assert markdown_table(["a", "b"], [["1", "2"], ["3", "4"]]) == [
        "| a | b |",
        "|---|---|",
        "| 1 | 2 |",
        "| 3 | 4 |",
    ]


def test_a_row_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match="a row of 1 cells in a table of 2 columns"):
        markdown_table(["a", "b"], [["1"]])
