"""The benchmarks' records: `--record` writes what a run printed, with its conditions, and the
index of `benchmarks/results/` is what the records say (the docs quote the index, not figures of their own)."""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"


def load_record():
    spec = importlib.util.spec_from_file_location("record", BENCHMARKS / "record.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


record = load_record()
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py") if p.name != "record.py")


def fake_benchmark(tmp_path, argv, fail=False):
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=3)
    record.add_argument(parser)
    args = parser.parse_args(argv)
    with record.recording(args, "toy_speed", results=tmp_path, argv=argv) as run:
        print(f"{args.n} things at 12.5 things/s")
        if fail:
            raise RuntimeError("the benchmark broke")
        run.headline(f"ours   {args.n}x the\n reference")


def test_without_record_a_run_prints_and_writes_nothing(tmp_path, capsys):
    fake_benchmark(tmp_path, [])
    assert capsys.readouterr().out == "3 things at 12.5 things/s\nheadline: ours 3x the reference\n"
    assert list(tmp_path.iterdir()) == []


def test_a_recorded_run_keeps_its_output_command_conditions_and_headline(tmp_path, capsys):
    fake_benchmark(tmp_path, ["--n", "4", "--record"])
    out = capsys.readouterr().out
    assert out.startswith("4 things at 12.5 things/s\nheadline: ours 4x the reference\n")  # still printed
    text = (tmp_path / "toy_speed.md").read_text()
    fields, headlines = record.read_record(tmp_path / "toy_speed.md")
    assert fields["command"] == "python benchmarks/toy_speed.py --n 4 --record"
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", fields["date"])
    assert re.fullmatch(r"[\d.]+ at the start, [\d.]+ at the end", fields["load average (1 min)"])
    assert re.search(r", \d+ cores, torch \w+$", fields["CPU"]) and "torch " in fields["versions"]
    assert headlines == ["ours 4x the reference"]
    assert "```\n4 things at 12.5 things/s\nheadline: ours 4x the reference\n```" in text
    index = (tmp_path / "README.md").read_text()
    assert "## [toy_speed](toy_speed.md)\n\n- ours 4x the reference\n" in index
    assert fields["CPU"] in index and fields["date"] in index


def test_a_run_that_fails_writes_no_record(tmp_path):
    with pytest.raises(RuntimeError, match="the benchmark broke"):
        fake_benchmark(tmp_path, ["--record"], fail=True)
    assert list(tmp_path.iterdir()) == []
    assert sys.stdout is not None and not isinstance(sys.stdout, record._Tee)


def test_a_file_that_is_not_a_record_is_refused(tmp_path):
    (tmp_path / "notes.md").write_text("# some notes\n")
    with pytest.raises(ValueError, match=r"notes.md is not a benchmark record: no command, date"):
        record.format_index(tmp_path)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_every_benchmark_takes_record_and_has_a_record(script):
    source = script.read_text()
    assert "record.add_argument(" in source and "record.recording(" in source and ".headline(" in source
    names = re.findall(r'record\.recording\(args, "(\w+)"', source)
    assert names and all((record.RESULTS / f"{name}.md").is_file() for name in names), (
        f"no record of {names}: run `python benchmarks/{script.name} --record`")
    for name in names:
        command = record.read_record(record.RESULTS / f"{name}.md")[0]["command"]
        assert command.startswith(f"python benchmarks/{script.name} ") and "--record" in command, command


def test_the_index_is_what_the_records_say():
    assert (record.RESULTS / record.INDEX).read_text() == record.format_index()


def test_the_docs_point_at_the_records_for_speed_figures():
    readme = (ROOT / "README.md").read_text()
    assert "benchmarks/results/README.md" in readme
    for script in SCRIPTS:
        assert f"benchmarks/{script.name}" in readme, f"the README does not name {script.name}"


def load_script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_fresh_clone_record_reads_the_demo_and_the_test_summary():
    fresh = load_script("fresh_clone_check")
    demo = ("SAC agent data/results/sac-dense-s0, scenario dense, seed 0: 208 decisions, return 1452.6\n"
            "ended by: goal\n  entrance      reached at decision 30\nsaved runs/demo/episode.gif\n")
    assert fresh.demo_line(demo) == ("SAC agent data/results/sac-dense-s0, scenario dense, seed 0: 208 decisions, "
                                     "return 1452.6; ended by: goal")
    tests = "....\n======= 778 passed, 12 warnings in 927.10s (0:15:27) =======\n"
    assert fresh.test_summary(tests) == "778 passed, 12 warnings in 927.10s (0:15:27)"
    assert fresh.test_summary("...\n780 passed in 12.00s\n") == "780 passed in 12.00s"
    with pytest.raises(ValueError, match="no pytest summary line"):
        fresh.test_summary("3 failed, 775 passed in 900s")  # "passed" is not where the line begins
    with pytest.raises(ValueError, match="no episode line"):
        fresh.demo_line("saved runs/demo/episode.gif\n")
    fields = {"command": "python scripts/fresh_clone_check.py --record", "commit": "abc1234", "python": "Python 3.11.9",
              "CPU": "a CPU, 2 cores, torch AVX2", "load": "0.50 at the start, 2.00 at the end", "date": "2026-01-01 00:00 UTC"}
    text = fresh.format_record(fields, {"install": 101.6, "demo": 15.2, "tests": 927.1}, "seed 0; ended by: goal",
                               "778 passed in 927.10s")
    assert "| `python -m pip install -r environment.txt` | 102 | installed |" in text
    assert "| `CI=true python -m pytest` | 927 | 778 passed in 927.10s |" in text


def test_each_fresh_clone_step_logs_as_it_goes_and_a_failure_names_its_log(tmp_path, capsys):
    fresh = load_script("fresh_clone_check")
    seconds, output = fresh.run_step("demo", Path(sys.executable), ["-c", "print('ended by: goal')"], tmp_path, tmp_path, {})
    assert output == "ended by: goal\n" == (tmp_path / "demo.log").read_text() and seconds >= 0
    with pytest.raises(SystemExit, match=r"tests failed \(exit 3\) after \d+ s: see .*tests.log"):
        fresh.run_step("tests", Path(sys.executable), ["-c", "import sys; print('1 failed'); sys.exit(3)"],
                       tmp_path, tmp_path, {})
    assert (tmp_path / "tests.log").read_text() == "1 failed\n"


def test_the_readme_s_set_up_figures_come_from_the_fresh_clone_record():
    record_file = ROOT / "docs" / "fresh_clone.md"
    text = record_file.read_text()
    assert text.startswith("# The README's two commands in a fresh clone\n\nWritten by `python scripts/fresh_clone_check.py")
    rows = re.findall(r"^\| `(.+?)` \| (\d+) \| (.+) \|$", text, flags=re.M)
    assert [command for command, *_ in rows] == ["python -m pip install -r environment.txt", "python -m drlurban demo",
                                                 "CI=true python -m pytest"]
    assert re.fullmatch(r"\d+ passed.* in [\d.]+s.*", rows[2][2]), rows[2]
    readme = (ROOT / "README.md").read_text()
    assert "docs/fresh_clone.md" in readme[:3000]
    assert not re.search(r"\b\d+ tests\b", readme[:3000]), "the README's opening types a test count of its own"


def test_the_fresh_clone_check_refuses_a_missing_interpreter_and_a_used_folder(tmp_path, capsys):
    fresh = load_script("fresh_clone_check")
    with pytest.raises(SystemExit):
        fresh.main(["--python", "no-such-python3.99", "--work", str(tmp_path / "new")])
    assert "--python 'no-such-python3.99' is not an interpreter on PATH" in capsys.readouterr().err
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit):
        fresh.main(["--python", sys.executable, "--work", str(tmp_path / "used")])
    assert "is not empty; give a new or empty folder (nothing in it is overwritten)" in capsys.readouterr().err
    assert (tmp_path / "used" / "notes.txt").read_text() == "mine"


def toy_notebook(path, cells):
    import nbformat

    notebook = nbformat.v4.new_notebook()
    notebook.cells = [nbformat.v4.new_markdown_cell("# a toy")] + [nbformat.v4.new_code_cell(c) for c in cells]
    nbformat.write(notebook, path)
    return path


def test_a_notebook_is_timed_with_its_budgets_environment_and_left_unwritten(tmp_path, monkeypatch):
    timings = load_script("notebook_timings")
    toy = toy_notebook(tmp_path / "toy.ipynb", [
        "import os, time\nseen = os.environ.get('CI')",
        "time.sleep(0.5)\n",
        "open('ci.txt', 'w').write(str(seen))",
    ])
    before = toy.read_text()
    monkeypatch.setenv("CI", "kept")
    for ci, expected in ((None, "None"), ("true", "true")):
        seconds, number, line, slowest = timings.time_notebook(toy, ci, timeout=60)
        assert (tmp_path / "ci.txt").read_text() == expected, "the kernel runs with the budgets' CI"
        assert number == 3 and line == "time.sleep(0.5)" and 0.5 <= slowest <= seconds
    assert toy.read_text() == before, "the notebook file is not written"
    assert os.environ["CI"] == "kept", "the caller's CI is restored"


def test_a_failing_notebook_names_its_cell_and_records_nothing(tmp_path, monkeypatch):
    timings = load_script("notebook_timings")
    toy = toy_notebook(tmp_path / "toy.ipynb", ["x = 1", "raise RuntimeError('broken cell')"])
    with pytest.raises(SystemExit, match=r"toy.ipynb failed at cell 3; nothing recorded:[\s\S]*broken cell"):
        timings.time_notebook(toy, "true", timeout=60)


def test_a_notebook_timing_record_replaces_only_its_budgets_part(tmp_path, capsys):
    timings = load_script("notebook_timings")
    record = tmp_path / "timings.md"
    fields = {"command": "python scripts/notebook_timings.py --record", "date": "2026-01-01 00:00 UTC",
              "commit": "abc1234", "CPU": "a CPU, 2 cores, torch AVX2", "load": "0.10 at the start, 1.00 at the end"}
    full = timings.format_part("full", [("04_ddqn", 300.4, 12, "history = train(...)", 250.6),
                                        ("05_td3", 100.0, 3, "import x | y", 50.0)], fields)
    assert "| `04_ddqn` | 300 | 12: `history = train(...)` | 251 |" in full
    assert "| `05_td3` | 100 | 3: `import x / y` | 50 |" in full and "| all | 400 | | |" in full
    timings.write_record("full", full, record)
    assert "(not measured yet)" in record.read_text().split(timings.marker("ci"))[1]
    timings.write_record("ci", timings.format_part("ci", [("04_ddqn", 20.0, 12, "x", 9.0)], fields), record)
    text = record.read_text()
    assert full in text and "| `04_ddqn` | 20 | 12: `x` | 9 |" in text and "not measured" not in text
    for argv, message in ((["99_none"], "no notebook '99_none' in notebooks; the series is 00_overview,"),
                          (["04_ddqn", "--record"], "--record times the whole series in one run"),
                          (["--timeout", "0"], "--timeout 0: give a positive number of seconds")):
        with pytest.raises(SystemExit):
            timings.main(argv)
        assert message in capsys.readouterr().err


def test_the_notebooks_running_times_come_from_the_timing_record():
    timings = load_script("notebook_timings")
    text = timings.RECORD.read_text()
    assert text.startswith(timings.HEADER)
    for budgets, (heading, _) in timings.BUDGETS.items():
        part = text.split(timings.marker(budgets))[1].split(timings.marker(budgets, end=True))[0]
        assert part.startswith(f"## {heading}\n"), "run python scripts/notebook_timings.py [--ci] --record"
        rows = re.findall(r"^\| `(\w+)` \| (\d+) \| (\d+): `.*` \| (\d+) \|$", part, flags=re.M)
        assert [name for name, *_ in rows] == timings.series(), budgets
    readme = (ROOT / "README.md").read_text()
    assert "notebooks/timings.md" in readme[:3000]
    typed = re.compile(r"few minutes|better part of|minutes on a laptop|seconds, not hours", re.I)
    for path in [ROOT / "README.md", *sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))]:
        assert not typed.search(path.read_text()), f"{path.name} types a running time of its own"
