"""Every widget a notebook makes leaves a static figure beside it.

A widget (`ipywidgets.interact`, a slider) draws only in a live kernel: a headless run, nbmake,
GitHub's viewer or an HTML export shows an empty space where it was. So each cell whose outputs
hold a widget must also hold an image of its own (the default view drawn once with matplotlib).

The notebooks that make widgets are found from their source (a cell that calls `interact` or a
`widgets.` constructor); only those are executed here, once each, with CI=true as nbmake runs
them (tqdm's progress bars, widgets too in a kernel, are off under CI; a cell that showed a widget
its source does not make would fail the test). The notebooks' own running times with CI=true:
notebooks/timings.md.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
WIDGET = "application/vnd.jupyter.widget-view+json"
IMAGE = "image/png"
MAKES_WIDGET = re.compile(r"\binteract(ive)?\s*\(|\bwidgets\.\w+\(")  # an import alone makes none


def widget_cells(notebook: nbformat.NotebookNode) -> list[int]:
    """Indices of the code cells whose source makes a widget."""
    return [i for i, cell in enumerate(notebook.cells)
            if cell.cell_type == "code" and MAKES_WIDGET.search(cell.source)]


def read(path: Path) -> nbformat.NotebookNode:
    return nbformat.read(path, as_version=4)


WITH_WIDGETS = [p for p in NOTEBOOKS if widget_cells(read(p))]


def mime_types(cell) -> set[str]:
    return {kind for output in cell.get("outputs", []) for kind in output.get("data", {})}


def test_the_notebooks_with_widgets_are_found():
    assert len(NOTEBOOKS) >= 10, NOTEBOOKS
    names = [p.name for p in WITH_WIDGETS]
    # the pattern finds the widget cells of the series as it stands (a notebook may add more)
    for expected in ("01_task_and_traffic.ipynb", "02_birdview.ipynb", "03_vae.ipynb", "05_td3.ipynb"):
        assert expected in names, names
    cell = nbformat.v4.new_code_cell("widgets.interact(show, step=widgets.IntSlider(0, 0, 9))")
    assert widget_cells(nbformat.v4.new_notebook(cells=[cell])) == [0]
    assert widget_cells(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("plt.plot(x)")])) == []


@pytest.fixture(scope="module", params=WITH_WIDGETS, ids=lambda p: p.stem)
def executed(request):
    """One notebook executed top to bottom in its folder, with CI=true, outputs kept."""
    path = request.param
    notebook = read(path)
    previous = os.environ.get("CI")
    os.environ["CI"] = "true"  # the kernel inherits it: small budgets, as under nbmake
    try:
        # 180 s a cell, as nbmake's (pyproject.toml): a kernel that stops answering times out and is run again
        NotebookClient(notebook, timeout=180, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    finally:
        if previous is None:
            del os.environ["CI"]
        else:
            os.environ["CI"] = previous
    return path, notebook


@pytest.mark.slow
def test_each_widget_cell_also_leaves_an_image(executed):
    path, notebook = executed
    with_widget = [i for i, cell in enumerate(notebook.cells) if WIDGET in mime_types(cell)]
    # the check is not vacuous: every cell whose source makes a widget did display one
    assert with_widget == widget_cells(notebook), (
        f"{path.name}: cells {widget_cells(notebook)} make widgets, cells {with_widget} displayed one")
    missing = [i for i in with_widget if IMAGE not in mime_types(notebook.cells[i])]
    assert not missing, (
        f"{path.name}: cells {missing} show a widget but no static image; draw the default view "
        "with matplotlib in the same cell, for a headless run, nbmake, GitHub's viewer or an HTML export")
