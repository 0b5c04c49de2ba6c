"""How long the notebooks take to run, at their full size or with CI's small budgets.

    python scripts/notebook_timings.py [NOTEBOOK ...] [--ci] [--record]

Runs each notebook of the series (default: all of `notebooks/NN_*.ipynb`; a name such as
`04_ddqn` picks one) from top to bottom in a fresh kernel, as Run > Run All Cells does, and
prints its wall-clock and its slowest cell. Without `--ci` the notebooks run their full-size
live experiments (the environment variable CI removed); with `--ci`, the small budgets that
continuous integration runs (`CI=true`). The notebooks are read, never written: their outputs
in the repository stay as they are, and each writes its own runs to a new temporary folder.

With `--record`, a run of the whole series in which every notebook succeeds is written to
`notebooks/timings.md`, in the part for its budgets (the other part is kept), with the
commit, the CPU and its load: the one place the README's and the notebooks' running times
come from. A failing notebook stops the run, naming its cell, and records nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

from drlurban.experiments import machine, marked_text

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
RECORD = NOTEBOOKS / "timings.md"
BUDGETS = {  # budgets -> (the record's heading, the CI variable's value or None for removed)
    "full": ("Full size (CI unset): what a student runs", None),
    "ci": ("Small budgets (CI=true): what continuous integration runs", "true"),
}
HEADER = """# How long the notebooks take

Written by `python scripts/notebook_timings.py --record` (full size) and `python
scripts/notebook_timings.py --ci --record` (small budgets): each notebook run from top to bottom
in a fresh kernel, as Run > Run All Cells does. Seconds of wall-clock; the slowest cell is the
one that took longest, numbered among all the notebook's cells from 1 and named by its first
line. The times move with the machine and with what else runs on it (the load is given).
"""


def marker(budgets: str, end: bool = False) -> str:
    return f"<!-- {'end of ' if end else ''}{budgets}: written by scripts/notebook_timings.py -->\n"


def series() -> list[str]:
    """The numbered notebooks, in order: 00_overview, 01_task_and_traffic, ..."""
    return sorted(p.stem for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))


def resolve(names: list[str]) -> list[str]:
    """The notebooks named (with or without `.ipynb` or `notebooks/`), or the whole series."""
    known = series()
    picked = [Path(name).stem for name in names] or known
    unknown = [name for name in picked if name not in known]
    if unknown:
        raise ValueError(f"no notebook {', '.join(map(repr, unknown))} in {NOTEBOOKS.relative_to(ROOT)}; "
                         f"the series is {', '.join(known)}")
    return picked


def cell_seconds(cell) -> float | None:
    """A run cell's seconds, from the timestamps nbclient writes into its metadata."""
    stamps = cell.get("metadata", {}).get("execution", {})
    start, end = stamps.get("iopub.execute_input"), stamps.get("shell.execute_reply")
    if not start or not end:
        return None
    parse = lambda stamp: datetime.fromisoformat(stamp.replace("Z", "+00:00"))  # noqa: E731
    return (parse(end) - parse(start)).total_seconds()


def first_line(cell) -> str:
    lines = [line.strip() for line in cell.source.splitlines() if line.strip()]
    return lines[0] if lines else "(empty)"


def time_notebook(path: Path, ci: str | None, timeout: int) -> tuple[float, int, str, float]:
    """Run one notebook; its seconds, and its slowest cell's number, first line and seconds."""
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    saved = os.environ.get("CI")
    os.environ.pop("CI", None)
    if ci is not None:
        os.environ["CI"] = ci
    start = time.perf_counter()
    try:
        client.execute()  # the kernel inherits this environment
    except CellExecutionError as error:
        failed = next((n for n, cell in enumerate(notebook.cells, 1) if cell.cell_type == "code"
                       and any(out.get("output_type") == "error" for out in cell.get("outputs", []))), "?")
        raise SystemExit(f"{path.name} failed at cell {failed}; nothing recorded:\n{error}") from None
    finally:
        os.environ.pop("CI", None)
        if saved is not None:
            os.environ["CI"] = saved
    seconds = time.perf_counter() - start
    timed = [(cell_seconds(cell), n, cell) for n, cell in enumerate(notebook.cells, 1) if cell.cell_type == "code"]
    slowest, number, cell = max((t for t in timed if t[0] is not None), key=lambda t: t[0])
    return seconds, number, first_line(cell), slowest


def format_part(budgets: str, rows: list[tuple[str, float, int, str, float]], fields: dict[str, str]) -> str:
    heading, _ = BUDGETS[budgets]
    table = [f"## {heading}", "",
             f"`{fields['command']}` ({fields['date']}, commit {fields['commit']}) on {fields['CPU']};",
             f"load average {fields['load']} (1 min).", "",
             "| notebook | seconds | slowest cell | its seconds |", "|---|---|---|---|"]
    for name, seconds, number, line, slowest in rows:
        shown = line if len(line) <= 60 else line[:57] + "..."
        table.append(f"| `{name}` | {seconds:.0f} | {number}: `{shown.replace('|', '/')}` | {slowest:.0f} |")
    table.append(f"| all | {sum(row[1] for row in rows):.0f} | | |")
    return "\n".join(table) + "\n"


def write_record(budgets: str, part: str, record: Path = RECORD) -> None:
    """Put `part` between its budgets' markers in `record`, keeping the other part."""
    if not record.exists():
        record.write_text(HEADER + "".join(f"\n{marker(b)}(not measured yet)\n{marker(b, end=True)}" for b in BUDGETS))
    marked_text.rewrite_between(record, marker(budgets), marker(budgets, end=True), part)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("notebooks", nargs="*", help="names such as 04_ddqn (default: the whole series)")
    parser.add_argument("--ci", action="store_true", help="CI's small budgets (CI=true) instead of the full size")
    parser.add_argument("--record", action="store_true", help=f"write a run of the whole series to {RECORD.relative_to(ROOT)}")
    parser.add_argument("--timeout", type=int, default=7200, help="seconds a cell may take before the run fails (default 7200)")
    args = parser.parse_args(argv)
    try:
        names = resolve(args.notebooks)
    except ValueError as error:
        parser.error(str(error))
    if args.record and args.notebooks:
        parser.error("--record times the whole series in one run; name no notebook with it")
    if args.timeout <= 0:
        parser.error(f"--timeout {args.timeout}: give a positive number of seconds")
    budgets = "ci" if args.ci else "full"
    fields = {"command": " ".join(["python", "scripts/notebook_timings.py", *(sys.argv[1:] if argv is None else argv)]),
              "commit": machine.commit(), "CPU": machine.cpu_name(),
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    start_load = machine.load()
    rows = []
    for name in names:
        print(f"{name}: running ({'CI=true' if args.ci else 'full size, CI unset'})", flush=True)
        seconds, number, line, slowest = time_notebook(NOTEBOOKS / f"{name}.ipynb", BUDGETS[budgets][1], args.timeout)
        print(f"{name}: {seconds:.0f} s; slowest cell {number} ({line}): {slowest:.0f} s", flush=True)
        rows.append((name, seconds, number, line, slowest))
    print(f"all: {sum(row[1] for row in rows):.0f} s")
    fields["load"] = f"{start_load:.2f} at the start, {machine.load():.2f} at the end"
    if args.record:
        write_record(budgets, format_part(budgets, rows, fields))
        print(f"recorded in {RECORD}")


if __name__ == "__main__":
    main()
