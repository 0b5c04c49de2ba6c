"""The parts of a documentation file that a script writes: the text between two marker lines.

The README's results, data/vae/README.md's table of the VAEs, data/snapshots/README.md's table
and the two parts of notebooks/timings.md are written by the scripts that compute them; the
prose around them is written by hand.
A file whose markers are missing, doubled or out of order is refused, naming the file, so a
script never writes its part over the prose.
"""

from __future__ import annotations


def replace_between(text: str, start: str, end: str, content: str, where: str) -> str:
    """`text` with what lies between the markers `start` and `end` replaced by `content`, as it
    is (its line breaks included; the markers stay); `where` names the file in the error."""
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"{where} must hold the marker lines {start!r} and {end!r} once each, in that order")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return head + start + content + end + tail


def rewrite_between(path, start: str, end: str, content: str) -> None:
    """Write `content` between the markers of the file at `path` (a `pathlib.Path`), in place; a
    file without its markers stops the script with `replace_between`'s message, unchanged."""
    try:
        path.write_text(replace_between(path.read_text(), start, end, content, str(path)))
    except ValueError as error:
        raise SystemExit(str(error)) from None
