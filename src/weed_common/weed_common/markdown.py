"""Markdown tables for the reports the commands print and write."""
from __future__ import annotations

from collections.abc import Iterable, Sequence


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[object]], numeric: Sequence[bool]) -> str:
    """A markdown table; `numeric` columns are right-aligned."""
    lines = ['| ' + ' | '.join(headers) + ' |', '| ' + ' | '.join('---:' if n else '---' for n in numeric) + ' |']
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    return '\n'.join(lines)
