"""Run the README's two commands as a newcomer would: a fresh clone, a new virtual environment.

    python scripts/fresh_clone_check.py [--python python3.11] [--work DIR] [--record]

Clones this repository's committed HEAD into a new folder, makes a virtual environment there
with `--python`, and times the README's commands in the clone: `python -m pip install -r
environment.txt`, `python -m drlurban demo` and `CI=true python -m pytest` (the notebooks
through nbmake, with small budgets; the browser tests need Chromium at /usr/bin/chromium, which
`.ci/run` installs, or `DRLURBAN_SKIP_BROWSER=1`). Each command's output goes to a log in the
work folder. With `--record`, a run in which all three succeed is written to
`docs/fresh_clone.md` (the seconds, the test summary, the commit, the CPU and its load): the
one place the README's set-up figures come from. A failing command stops the check, names its
log and records nothing.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from drlurban.experiments import machine

ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "docs" / "fresh_clone.md"
STEPS = (  # (name, the command as the README gives it, its arguments after the venv's python)
    ("install", "python -m pip install -r environment.txt", ["-m", "pip", "install", "-q", "-r", "environment.txt"]),
    ("demo", "python -m drlurban demo", ["-m", "drlurban", "demo"]),
    ("tests", "CI=true python -m pytest", ["-m", "pytest"]),
)
SUMMARY = re.compile(r"^=*\s*(\d+ passed.*? in [\d.]+s.*?)\s*=*$", re.M)


def test_summary(output: str) -> str:
    """pytest's last summary line ("778 passed, 12 warnings in 927.10s (0:15:27)")."""
    found = SUMMARY.findall(output)
    if not found:
        raise ValueError("no pytest summary line ('N passed ... in S s') in the test output")
    return found[-1]


def demo_line(output: str) -> str:
    """How the demo's episode went, from its printed lines: "<driver>, scenario dense, seed 0:
    208 decisions, return 1452.6; ended by: goal"."""
    episode = [line.strip() for line in output.splitlines() if re.search(r": \d+ decisions, return ", line)]
    ended = [line.strip() for line in output.splitlines() if line.startswith("ended by: ")]
    if not episode or not ended:
        raise ValueError("the demo printed no episode line ('...: N decisions, return R') or no 'ended by:' line")
    return f"{episode[-1]}; {ended[-1]}"


def format_record(fields: dict[str, str], seconds: dict[str, float], demo: str, tests: str) -> str:
    lines = ["# The README's two commands in a fresh clone", "",
             f"Written by `{fields['command']}`: a clone of commit {fields['commit']}, a new virtual environment",
             f"({fields['python']}), on {fields['CPU']}; load average {fields['load']} (1 min); {fields['date']}.",
             "The times move with the machine and with what else runs on it.", "",
             "| command | seconds | result |", "|---|---|---|"]
    results = {"install": "installed", "demo": demo, "tests": tests}
    lines += [f"| `{readme}` | {seconds[name]:.0f} | {results[name]} |" for name, readme, _ in STEPS]
    return "\n".join(lines) + "\n"


def run_step(name: str, python: Path, args: list[str], clone: Path, logs: Path, env: dict) -> tuple[float, str]:
    """Run one command in the clone, its output written to `<name>.log` as it goes (`tail -f` it)."""
    log = logs / f"{name}.log"
    print(f"{name}: running, output in {log}", flush=True)
    start = time.perf_counter()
    with log.open("w") as out:
        done = subprocess.run([str(python), *args], cwd=clone, env=env, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{name} failed (exit {done.returncode}) after {seconds:.0f} s: see {log}")
    print(f"{name}: {seconds:.0f} s", flush=True)
    return seconds, log.read_text()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--python", default="python3.11", help="the interpreter the venv is made with (default python3.11)")
    parser.add_argument("--work", type=Path, default=None, help="an empty or new folder for the clone, venv and logs "
                                                                "(default: a new temporary folder, kept)")
    parser.add_argument("--record", action="store_true", help=f"write a successful run to {RECORD.relative_to(ROOT)}")
    args = parser.parse_args(argv)
    if shutil.which(args.python) is None:
        parser.error(f"--python {args.python!r} is not an interpreter on PATH; name one, e.g. --python python3.11")
    work = args.work or Path(tempfile.mkdtemp(prefix="drlurban-fresh-"))
    if work.exists() and any(work.iterdir()):
        parser.error(f"--work {work} is not empty; give a new or empty folder (nothing in it is overwritten)")
    work.mkdir(parents=True, exist_ok=True)
    clone, venv = work / "drlurban", work / "venv"
    fields = {"command": " ".join(["python", "scripts/fresh_clone_check.py", *(sys.argv[1:] if argv is None else argv)]),
              "commit": machine.commit(), "CPU": machine.cpu_name(),
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    if "uncommitted" in fields["commit"]:
        print(f"note: the working tree differs from {fields['commit'].split()[0]}; the clone has the commit only")
    start_load = machine.load()
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    subprocess.run([args.python, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    fields["python"] = subprocess.run([str(python), "--version"], capture_output=True, text=True).stdout.strip()
    # the new user's shell: this venv first on PATH, none of ours, CI set for the tests only
    path = [p for p in os.environ.get("PATH", "").split(os.pathsep) if not os.environ.get("VIRTUAL_ENV")
            or not p.startswith(os.environ["VIRTUAL_ENV"])]
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "CI")}
    env["PATH"] = os.pathsep.join([str(venv / "bin"), *path])
    seconds, outputs = {}, {}
    for name, _, step_args in STEPS:
        step_env = dict(env, CI="true") if name == "tests" else env
        seconds[name], outputs[name] = run_step(name, python, step_args, clone, work, step_env)
    tests = test_summary(outputs["tests"])
    print(f"tests: {tests}")
    fields["load"] = f"{start_load:.2f} at the start, {machine.load():.2f} at the end"
    if args.record:
        demo = demo_line(outputs["demo"]).replace(f"{clone}{os.sep}", "")  # the clone's paths, relative to it
        RECORD.write_text(format_record(fields, seconds, demo, tests))
        print(f"recorded in {RECORD}")


if __name__ == "__main__":
    main()
