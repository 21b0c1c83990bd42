"""Markdown tables of the result files and the report, laid out by tabulate (GitHub's pipe tables)."""

from __future__ import annotations


def markdown_table(headers, rows) -> list[str]:
    """A GitHub markdown table as lines: the header, its rule, one line per row, the columns padded
    to one width. Every cell is shown as given, as text (``str``): no number is parsed or
    reformatted, so "0.050" stays "0.050"; a pipe in a cell is escaped (a backslash before it), so
    it stays inside its cell.

    Args:
        headers: the column names.
        rows: one sequence of cells per line, as many as ``headers``.
    """
    from tabulate import tabulate  # optional: the report extra

    text = tabulate(
        [[str(c).replace("|", r"\|") for c in row] for row in rows],  # a pipe in a cell stays in it
        headers=[str(h) for h in headers],
        tablefmt="github",
        disable_numparse=True,
    )
    return text.splitlines()
