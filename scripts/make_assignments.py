"""Make the course assignments' student notebooks and autograders with Otter Assign.

    python scripts/make_assignments.py                 # every assignment
    python scripts/make_assignments.py 03_ddqn 05_sac  # some of them
    python scripts/make_assignments.py --check         # is every committed student notebook up to date?
    python scripts/make_assignments.py --out DIR       # write under DIR instead of notebooks/assignments
    python scripts/make_assignments.py --record        # also grade each unfilled student notebook and
                                                       # write the times to notebooks/assignments/timings.md

Each instructor notebook `notebooks/assignments/source/<name>/<name>.ipynb` (solutions, visible
and hidden checks, in Otter's cell markers) goes through `otter assign`, which also runs every
check against the solutions and fails if one does not pass (`--no-run-tests` skips that). It
writes

- `student/<name>/<name>.ipynb`: the gaps and the visible checks, to hand out (committed);
- `autograder/<name>/<name>-autograder.zip`: every check, for `otter run` or Gradescope, and
  `autograder/<name>/<name>.ipynb`, the notebook with its solutions (not committed).

Otter gives the cells it adds random ids and the zip a timestamp in its name; here the cells
are numbered and the zip renamed, so that making the assignments again changes no student
notebook. The zip itself records file times and is therefore left out of git.

With `--record`, each assignment's `otter assign` (its solutions and every check) and an `otter
run` grading of its committed, unfilled student notebook are timed, and `timings.md` is written
with the machine, its load and the commit beside the seconds: the one place the instructor guide's
timings come from.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat

from drlurban.experiments import machine

ROOT = Path(__file__).resolve().parent.parent
ASSIGNMENTS = ROOT / "notebooks" / "assignments"
SOURCE = ASSIGNMENTS / "source"
TIMINGS = ASSIGNMENTS / "timings.md"


def assignment_names() -> list[str]:
    """Every folder of notebooks/assignments/source that holds a notebook of its own name."""
    return sorted(p.name for p in SOURCE.iterdir() if (p / f"{p.name}.ipynb").is_file())


def otter_env() -> dict:
    """The environment of an Otter command: the checks run in a kernel started by Otter, which
    must import this checkout's drlurban."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def otter_assign(name: str, result: Path, run_tests: bool = True) -> None:
    """`otter assign` on one instructor notebook into `result` (its student/ and autograder/)."""
    command = [sys.executable, "-m", "otter", "assign"]
    if not run_tests:
        command.append("--no-run-tests")
    command += [str(SOURCE / name / f"{name}.ipynb"), str(result)]
    env = otter_env()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"otter assign failed for {name}:\n{done.stdout}{done.stderr}")


def number_new_cells(notebook: Path, master_ids: set[str]) -> None:
    """Replace the random ids of the cells Otter added by ids from their position."""
    nb = nbformat.read(notebook, as_version=nbformat.NO_CONVERT)
    for i, cell in enumerate(nb.cells):
        if cell.get("id") not in master_ids:
            cell["id"] = f"otter-{i:03d}"
    nbformat.write(nb, notebook)


def make(name: str, out: Path, run_tests: bool = True) -> None:
    """Make one assignment's student and autograder folders under `out`."""
    master = nbformat.read(SOURCE / name / f"{name}.ipynb", as_version=nbformat.NO_CONVERT)
    master_ids = {cell.get("id") for cell in master.cells}
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / "result"
        otter_assign(name, result, run_tests)
        for notebook in result.glob("*/*.ipynb"):
            number_new_cells(notebook, master_ids)
        (zip_file,) = (result / "autograder").glob(f"{name}-autograder_*.zip")
        zip_file.rename(zip_file.with_name(f"{name}-autograder.zip"))
        for part in ("student", "autograder"):
            target = out / part / name
            if target.exists():
                shutil.rmtree(target)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copytree(result / part, target)


def grade(name: str, out: Path, graded: Path) -> subprocess.CompletedProcess:
    """`otter run` of the committed student notebook of `name` with the autograder made under
    `out`; Otter writes `results.json` into `graded`."""
    notebook = ASSIGNMENTS / "student" / name / f"{name}.ipynb"
    env = otter_env()
    return subprocess.run(
        [sys.executable, "-m", "otter", "run", "--no-logo", "-o", str(graded),
         "-a", str(out / "autograder" / name / f"{name}-autograder.zip"), str(notebook)],
        env=env, capture_output=True, text=True,
    )


def format_timings(rows: list[tuple[str, float, float]], fields: dict[str, str]) -> str:
    """timings.md: each assignment's seconds to make (with its checks) and to grade."""
    lines = ["# Assignment timings", "",
             f"Written by `{fields['command']}` ({fields['date']}, commit {fields['commit']}) on {fields['CPU']};",
             f"load average {fields['load']} (1 min). The times move with the machine and its load.", "",
             "| assignment | `otter assign` with every check on the solutions (s) | `otter run` of the unfilled student notebook (s) |",
             "|---|---|---|"]
    lines += [f"| `{name}` | {made:.0f} | {graded:.0f} |" for name, made, graded in rows]
    return "\n".join(lines) + "\n"


def record(names: list[str], out: Path, run_tests: bool) -> None:
    """Make `names` under `out`, timing each with a grading of its unfilled student notebook; write TIMINGS."""
    start_load, started, code = machine.load(), time.time(), machine.commit()
    rows = []
    for name in names:
        begin = time.perf_counter()
        make(name, out, run_tests)
        made = time.perf_counter() - begin
        with tempfile.TemporaryDirectory() as graded:
            begin = time.perf_counter()
            done = grade(name, out, Path(graded))
            seconds = time.perf_counter() - begin
        if done.returncode != 0:
            raise RuntimeError(f"otter run failed for {name}:\n{done.stdout}{done.stderr}")
        rows.append((name, made, seconds))
        print(f"{name}: made in {made:.0f} s, its unfilled student notebook graded in {seconds:.0f} s")
    fields = {
        "command": " ".join(["python", "scripts/make_assignments.py", *sys.argv[1:]]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(started)),
        "commit": code, "CPU": machine.cpu_name(),
        "load": f"{start_load:.2f} at the start, {machine.load():.2f} at the end",
    }
    TIMINGS.write_text(format_timings(rows, fields))
    print(f"timings in {TIMINGS}")


def out_of_date(names: list[str], made: Path) -> list[str]:
    """The committed student files that differ from those in `made`, or are missing from either."""
    stale = []
    for name in names:
        ours, theirs = ASSIGNMENTS / "student" / name, made / "student" / name
        files = {p.relative_to(ours) for p in ours.rglob("*") if p.is_file()} if ours.is_dir() else set()
        files |= {p.relative_to(theirs) for p in theirs.rglob("*") if p.is_file()}
        for path in sorted(files):
            if not (ours / path).is_file() or not (theirs / path).is_file() or not filecmp.cmp(ours / path, theirs / path, shallow=False):
                stale.append(f"student/{name}/{path}")
    return stale


def run(names: list[str], out: Path, run_tests: bool, check: bool, timed: bool = False) -> None:
    """Make the assignments `names` under `out`, or with `check` compare them with the committed
    ones, or with `timed` make them and record their timings."""
    if timed:
        record(names, out, run_tests)
        return
    if check:
        with tempfile.TemporaryDirectory() as tmp:
            for name in names:
                make(name, Path(tmp), run_tests)
            stale = out_of_date(names, Path(tmp))
        if stale:
            raise RuntimeError("out of date (run python scripts/make_assignments.py):\n  " + "\n  ".join(stale))
        print(f"{len(names)} student notebooks up to date")
        return
    for name in names:
        make(name, out, run_tests)
        print(f"{name}: {out / 'student' / name}, {out / 'autograder' / name / (name + '-autograder.zip')}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", help="assignments to make (default: all)")
    parser.add_argument("--out", type=Path, default=ASSIGNMENTS, help="folder for student/ and autograder/")
    parser.add_argument("--no-run-tests", action="store_true", help="do not run the checks against the solutions")
    parser.add_argument("--check", action="store_true", help="make into a temporary folder and report stale student notebooks")
    parser.add_argument("--record", action="store_true",
                        help=f"also grade each unfilled student notebook, and write the times to {TIMINGS.relative_to(ROOT)}")
    args = parser.parse_args()
    if args.record and (args.check or args.out != ASSIGNMENTS or args.names):
        parser.error("--record makes every assignment where it is handed out and times them all in one run: "
                     "it takes no assignment names, --check or --out")
    known = assignment_names()
    names = args.names or known
    unknown = sorted(set(names) - set(known))
    if unknown:
        parser.error(f"unknown assignment(s) {unknown}; known: {known}")

    try:
        run(names, args.out, not args.no_run_tests, args.check, args.record)
    except RuntimeError as error:
        raise SystemExit(str(error)) from None


if __name__ == "__main__":
    main()
