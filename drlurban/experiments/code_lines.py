"""Where the code computes an equation: the lines of a function's source that carry a marker.

The algorithm notebooks set the paper's equations beside the library lines that implement
them. A line copied into a notebook goes stale when the code changes; `marked_lines` reads the
source as it is now (`inspect`), so a notebook shows the very line that runs, with its file and
line number, and fails loudly when a marker (an equation's comment such as "(eq. 13)", a
variable's name) is no longer there.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import pandas as pd

#: The folder that holds the drlurban package: file names are shown relative to it.
SOURCE_ROOT = Path(__file__).resolve().parents[2]


def _where(path: str) -> str:
    file = Path(path).resolve()
    try:
        return file.relative_to(SOURCE_ROOT).as_posix()
    except ValueError:
        return str(file)


def marked_lines(obj, *markers: str) -> pd.DataFrame:
    """The lines of `obj`'s source (a function, method, class or module) that contain each
    marker (plain text, case-sensitive): one row a line, in the order of `markers`, with
    `marker`, `where` ("drlurban/agents/sac.py:176") and `code` (the line, stripped).

    Why: a notebook points at the line that computes an equation instead of a copy of it.
    Raises ValueError for an object without source, an empty or non-string marker, or a
    marker that no line contains (naming it), so that a notebook cannot point at a line that
    is gone."""
    if not markers:
        raise ValueError("give at least one marker (text that the wanted line contains)")
    for marker in markers:
        if not isinstance(marker, str) or not marker.strip():
            raise ValueError(f"a marker must be non-blank text, got {marker!r}")
    obj = inspect.unwrap(obj) if callable(obj) else obj  # a decorated function: its own source, not the decorator's
    try:
        lines, first = inspect.getsourcelines(obj)
        where = _where(inspect.getsourcefile(obj))
    except (TypeError, OSError) as error:
        raise ValueError(f"{obj!r} has no source to read: give a function, method, class or module ({error})") from None
    first = max(first, 1)  # a module's lines start at 0
    rows = []
    for marker in markers:
        found = [{"marker": marker, "where": f"{where}:{first + i}", "code": line.strip()}
                 for i, line in enumerate(lines) if marker in line]
        if not found:
            name = getattr(obj, "__qualname__", getattr(obj, "__name__", repr(obj)))
            raise ValueError(f"no line of {name} ({where}) contains {marker!r}")
        rows += found
    return pd.DataFrame(rows, columns=["marker", "where", "code"])


def show_lines(obj, *markers: str) -> None:
    """Prints `marked_lines(obj, *markers)` as one line each, `where  code`, for a notebook
    cell: the full lines (a DataFrame's display would cut them short)."""
    table = marked_lines(obj, *markers)
    width = int(table["where"].str.len().max())
    for where, code in zip(table["where"], table["code"]):
        print(f"{where:<{width}}  {code}")
