"""Markdown tables: headers, right-aligned numeric columns, one line per row."""
from __future__ import annotations

from weed_common.markdown import markdown_table


def test_numeric_columns_are_right_aligned_and_cells_printed_as_text():
    assert markdown_table(['a', 'n'], [('x', 1), ('y', 2.5)], [False, True]) == (
        '| a | n |\n| --- | ---: |\n| x | 1 |\n| y | 2.5 |')


def test_a_table_without_rows_is_its_header():
    assert markdown_table(['a'], [], [False]) == '| a |\n| --- |'
