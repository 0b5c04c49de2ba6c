"""The course assignments (notebooks/assignments), through Otter as an instructor uses them:
the instructor notebooks pass all their checks, the committed student notebooks are what
`scripts/make_assignments.py` makes of them, and a student notebook with its gaps unfilled
scores 0 with a readable message for every check instead of crashing the grader."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import make_assignments  # noqa: E402

NAMES = make_assignments.assignment_names()
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def test_five_assignments_each_handed_out():
    assert len(NAMES) >= 5, NAMES
    student = sorted(p.name for p in (make_assignments.ASSIGNMENTS / "student").iterdir() if p.is_dir())
    assert student == NAMES, "every instructor notebook has a committed student notebook, and no other is there"
    for name in NAMES:
        config = nbformat.read(make_assignments.SOURCE / name / f"{name}.ipynb", as_version=4).cells[0].source
        assert config.startswith("# ASSIGNMENT CONFIG") and f"name: {name}\n" in config, name


def test_nbmake_leaves_the_assignments_alone():
    collected = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "notebooks"],
        cwd=ROOT, env=ENV, capture_output=True, text=True,
    ).stdout
    assert "02_birdview.ipynb" in collected, collected
    assert "assignments" not in collected, collected


@pytest.fixture(scope="module", params=NAMES)
def made(request, tmp_path_factory):
    """One assignment made into a temporary folder; `otter assign` runs every check on the solutions."""
    name = request.param
    out = tmp_path_factory.mktemp(name)
    make_assignments.make(name, out)  # raises RuntimeError with Otter's report if a check fails
    return name, out


@pytest.mark.slow
def test_instructor_notebook_passes_its_checks(made):
    name, out = made
    assert (out / "autograder" / name / f"{name}-autograder.zip").is_file()
    solutions = nbformat.read(out / "autograder" / name / f"{name}.ipynb", as_version=4)
    assert solutions.metadata["otter"]["tests"], "the autograder notebook carries the checks"


@pytest.mark.slow
def test_student_notebook_is_up_to_date(made):
    name, out = made
    stale = make_assignments.out_of_date([name], out)
    assert not stale, f"regenerating changed {stale}: run python scripts/make_assignments.py {name}"


@pytest.mark.slow
def test_unfilled_student_notebook_fails_readably(made, tmp_path):
    name, out = made
    graded = subprocess.run(
        [sys.executable, "-m", "otter", "run", "--no-logo", "-o", str(tmp_path),
         "-a", str(out / "autograder" / name / f"{name}-autograder.zip"),
         str(make_assignments.ASSIGNMENTS / "student" / name / f"{name}.ipynb")],
        env=ENV, capture_output=True, text=True,
    )
    assert graded.returncode == 0 and "Traceback" not in graded.stdout + graded.stderr, graded.stdout + graded.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    questions = [t for t in results["tests"] if t["name"] != "Public Tests"]
    assert questions and all(t["score"] == 0 and t["max_score"] > 0 for t in questions), questions
    for question in questions:
        failures = question["output"].count("Test case failed")
        assert failures > 0 and "Test case passed" not in question["output"], question["output"]
        # every failing check names the function to write, not an error deep inside the grader
        gaps = re.findall(r"NotImplementedError: (\w+): replace this line with your code", question["output"])
        assert len(gaps) == failures, question["output"]
