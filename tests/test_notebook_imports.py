"""Every walkthrough notebook imports drlurban before numpy.

numpy picks its loops when it is first imported; `import drlurban` before it switches the AVX-512
loops off (drlurban.sim.numpy_loops), so that a notebook's drives and its replays of recorded
episodes compute as the runs that recorded them did, on any x86-64 CPU. A Jupyter kernel starts
without numpy, so a notebook whose first import is drlurban gets the same loops as the command
line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def first_import(path: Path) -> str | None:
    """The module named first by the notebook's first import statement (None without one)."""
    for cell in nbformat.read(path, as_version=4).cells:
        if cell.cell_type != "code":
            continue
        source = "\n".join(line for line in cell.source.splitlines() if not line.lstrip().startswith(("!", "%")))
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                return node.names[0].name
            if isinstance(node, ast.ImportFrom):
                return node.module
    return None


def test_the_walkthrough_notebooks_are_found():
    assert [p.name[:2] for p in NOTEBOOKS] == [f"{k:02d}" for k in range(10)]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_drlurban_is_imported_first(path):
    assert first_import(path) == "drlurban", f"{path.name} imports {first_import(path)!r} first"
