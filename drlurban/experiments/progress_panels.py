"""The columns of a run's progress.csv, a panel each group, against the decisions.

`plots.progress_curve` draws a live run's evaluation return; an algorithm notebook also
explains the other columns the training loop logs (`drlurban.agents.loop`: the returns, the
checkpoint shares, the episode length, the speed, and the agent's own losses), CleanRL's docs
do the same for theirs. `progress_panels` draws chosen groups of them for one run or several
(a live run, a shipped one), so that each column can be read beside what a healthy curve of it
looks like.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

Progress = str | os.PathLike | pd.DataFrame


def read_progress(run: Progress) -> pd.DataFrame:
    """A run's progress.csv as a table: `run` is the table itself, the run folder, or the csv.
    Empty cells (the loop leaves a loss empty in a row without updates) read as NaN."""
    if isinstance(run, pd.DataFrame):
        table = run
    elif isinstance(run, (str, os.PathLike)):
        path = Path(run)
        path = path / "progress.csv" if path.is_dir() else path
        if not path.is_file():
            raise ValueError(f"no progress.csv at {str(path)!r}; accepted: a run folder that holds one, or its path")
        table = pd.read_csv(path)
    else:
        raise ValueError(f"a run must be a pandas DataFrame, a run folder or a progress.csv path, got {run!r}")
    if "step" not in table.columns:
        raise ValueError(f"a progress table needs the column 'step' (decisions); its columns: {list(table.columns)}")
    return table


def progress_panels(runs: Progress | dict[str, Progress], panels, *, ncols: int = 3,
                    references: dict[str, tuple[float, str]] | None = None, title: str | None = None):
    """One panel per group of progress.csv columns, each column against `step` (the
    decisions), one line per run and column; returns the figure.

    `runs`: one run (a DataFrame, a run folder or a progress.csv) or a dict label -> run.
    `panels`: a list whose items are a column name or a tuple of column names drawn together
    (e.g. the five `reach_<checkpoint>` shares); every column must be in every run.
    Panels that hold only shares (`reach_...`) span 0 to 1. `references`: column -> (value,
    label), a dashed horizontal line on the panel that holds the column (a bound a healthy
    curve stays below, say). `ncols`: panels a row, a positive integer."""
    import matplotlib.pyplot as plt

    if isinstance(runs, dict):
        if not runs:
            raise ValueError("runs is an empty dict; accepted: one run, or a dict label -> run with at least one")
        tables = {str(label): read_progress(run) for label, run in runs.items()}
    else:
        tables = {"": read_progress(runs)}
    if isinstance(panels, str) or not panels:
        raise ValueError(f"panels must be a non-empty list of column names or tuples of them, got {panels!r}")
    groups = [(p,) if isinstance(p, str) else tuple(p) for p in panels]
    for group in groups:
        if not group or not all(isinstance(c, str) for c in group):
            raise ValueError(f"a panel must be a column name or a non-empty tuple of them, got {group!r}")
        for label, table in tables.items():
            missing = [c for c in group if c not in table.columns]
            if missing:
                run = f"run {label!r}" if label else "the run"
                raise ValueError(f"column {missing[0]!r} is not in {run}; accepted: {list(table.columns)}")
    if not (isinstance(ncols, int) and ncols >= 1):
        raise ValueError(f"ncols must be a positive integer, got {ncols!r}")
    references = references or {}
    for column in references:
        if not any(column in group for group in groups):
            raise ValueError(f"reference column {column!r} is in no panel; accepted: {sorted({c for g in groups for c in g})}")

    ncols = min(ncols, len(groups))
    nrows = -(-len(groups) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 2.8 * nrows), squeeze=False)
    for ax, group in zip(axes.ravel(), groups):
        for label, table in tables.items():
            for column in group:
                name = column if len(tables) == 1 else f"{label}: {column}"
                values = pd.to_numeric(table[column], errors="coerce")
                ax.plot(table["step"], values, marker="o" if len(table) <= 12 else None, ms=3, label=name)
        for column in group:
            if column in references:
                value, text = references[column]
                ax.axhline(value, ls="--", lw=0.8, c="gray", label=text)
        if all(c.startswith("reach_") for c in group):
            ax.set_ylim(-0.05, 1.05)
        ax.set(xlabel="decisions", title=", ".join(group) if len(group) <= 2 else group[0].split("_")[0] + "_...")
        if len(group) > 1 or len(tables) > 1 or any(c in references for c in group):
            ax.legend(fontsize=7)
    for ax in axes.ravel()[len(groups):]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
