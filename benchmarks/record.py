"""A benchmark run's record: what it printed, with the machine, load and code it ran on.

Every benchmark takes `--record`. With it, the run's output (teed: it still prints) is
written to `benchmarks/results/<name>.md` together with its command, the date, the commit,
the CPU, the load average before and after, and the library versions; then
`benchmarks/results/README.md`, the index of every record's headline, is rewritten from the
records. The docs quote no speed figure of their own: they point at the index, so that a
figure a reader sees is one a benchmark printed, with the conditions it was measured under
beside it. A new record replaces that benchmark's previous one (git keeps the history); a
run that fails writes nothing.

    with record.recording(args, "sim_speed") as run:
        ...                      # print as usual
        run.headline("...")      # the run's result in one sentence (printed too)
"""

from __future__ import annotations

import argparse
import io
import re
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from drlurban.experiments import machine

RESULTS = Path(__file__).resolve().parent / "results"
INDEX = "README.md"
FIELDS = ("command", "date", "commit", "CPU", "load average (1 min)", "versions")


def add_argument(parser: argparse.ArgumentParser) -> None:
    """The `--record` flag every benchmark takes."""
    parser.add_argument(
        "--record", action="store_true",
        help=f"also write this run's output, machine and load to {RESULTS.name}/<benchmark>.md "
             f"(replacing that benchmark's previous record) and rewrite {RESULTS.name}/{INDEX}",
    )


class _Tee(io.TextIOBase):
    """Writes to the terminal and keeps a copy."""

    def __init__(self, stream):
        self.stream, self.copy = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.stream.write(text)
        self.copy.write(text)
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


class Run:
    """One benchmark run; `headline` states its result in one sentence."""

    def __init__(self):
        self.headlines: list[str] = []

    def headline(self, text: str) -> None:
        text = " ".join(text.split())
        if not text:
            raise ValueError("a benchmark's headline must not be empty")
        self.headlines.append(text)
        print(f"headline: {text}")


def format_record(name: str, fields: dict[str, str], headlines: list[str], output: str) -> str:
    rows = "\n".join(f"| {key} | {fields[key]} |" for key in FIELDS)
    results = "\n".join(f"- {line}" for line in headlines) or "- (the run stated no headline)"
    return (f"# {name}\n\nWritten by `{fields['command']}`.\n\n| | |\n|---|---|\n{rows}\n\n"
            f"## Result\n\n{results}\n\n## Output\n\n```\n{output.rstrip()}\n```\n")


def read_record(path: Path) -> tuple[dict[str, str], list[str]]:
    """A record's fields and headlines, as `format_record` wrote them."""
    text = path.read_text()
    header = text.split("## Result", 1)[0]  # the output below may hold lines of its own that look like rows
    fields = dict(re.findall(r"^\| ([^|]+?) \| (.*) \|$", header, flags=re.M))
    missing = [key for key in FIELDS if key not in fields]
    if missing:
        raise ValueError(f"{path} is not a benchmark record: no {', '.join(missing)} (expected the fields {FIELDS})")
    result = text.split("## Result\n\n", 1)[1].split("\n\n## Output", 1)[0]
    return fields, [line[2:] for line in result.splitlines() if line.startswith("- ")]


def format_index(results: Path = RESULTS) -> str:
    """The index of every record in `results`: each benchmark's headline and conditions."""
    lines = ["# Benchmark records", "",
             "Written by the benchmarks' `--record` flag (`benchmarks/record.py`); each record holds the run's",
             "whole output. Figures move with the machine and its load: compare ratios measured in the same run,",
             "not rates across records.", ""]
    for path in sorted(results.glob("*.md")):
        if path.name == INDEX:
            continue
        fields, headlines = read_record(path)
        lines += [f"## [{path.stem}]({path.name})", "",
                  *(f"- {line}" for line in headlines),
                  f"- {fields['CPU']}; load average {fields['load average (1 min)']}; {fields['date']}; "
                  f"commit {fields['commit']}", ""]
    return "\n".join(lines)


@contextmanager
def recording(args: argparse.Namespace, name: str, results: Path = RESULTS, argv: list[str] | None = None,
              script: str | None = None):
    """Run a benchmark's body; with `args.record`, write its record `<name>.md` and the index when
    it succeeds. `script`: the benchmark's file, where it is not `<name>.py`."""
    run = Run()
    if not getattr(args, "record", False):
        yield run
        return
    argv = sys.argv[1:] if argv is None else argv
    start_load, started, code = machine.load(), time.time(), machine.commit()
    tee = _Tee(sys.stdout)
    sys.stdout = tee
    try:
        yield run
    finally:
        sys.stdout = tee.stream
    fields = {
        "command": " ".join(["python", f"benchmarks/{script or name + '.py'}", *argv]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(started)),
        "commit": code,
        "CPU": machine.cpu_name(),
        "load average (1 min)": f"{start_load:.2f} at the start, {machine.load():.2f} at the end",
        "versions": machine.versions(),
    }
    results.mkdir(parents=True, exist_ok=True)
    path = results / f"{name}.md"
    path.write_text(format_record(name, fields, run.headlines, tee.copy.getvalue()))
    (results / INDEX).write_text(format_index(results))
    print(f"recorded in {path} (index: {results / INDEX})")
