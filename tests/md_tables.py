"""Reading markdown tables in tests by their cells, whatever the columns' padding."""

import re


def cells(line: str) -> list[str]:
    """The stripped cells of one table line ("| a  | b |" -> ["a", "b"]); an escaped pipe (a
    backslash before it) stays inside its cell, unescaped."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def table_rows(text: str, header=None) -> list[list[str]]:
    """The rows' cells of a markdown table in ``text``: the table whose header is ``header``, or
    every table line but the headers' rules where ``header`` is None."""
    lines = text.splitlines()
    if header is None:
        return [cells(line) for line in lines if line.startswith("|") and not set(line) <= set("|-: ")]
    start = [cells(line) if line.startswith("|") else None for line in lines].index(list(header))
    rows = []
    for line in lines[start + 2 :]:  # past the header's rule
        if not line.startswith("|"):
            break
        rows.append(cells(line))
    return rows
