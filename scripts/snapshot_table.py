"""Write the table of data/snapshots/README.md from the snapshots' files and data/results.

    python scripts/snapshot_table.py

One row a snapshot folder (a run of data/results as it was published at a smaller budget): its
budget and goal share (`summary.json`), how its evaluation episodes ended (`episodes.csv`: the
furthest checkpoint and the ending, with the episodes' length), its command, and the run of
the same name in data/results where that run has the snapshot's settings (`config.json`, the
budget aside), i.e. the same run trained on; a run of that name with other settings is another
run, and the table says so. The text between the README's two table markers is replaced.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from drlurban.experiments.marked_text import rewrite_between

ROOT = Path(__file__).resolve().parent.parent
SNAPSHOTS = ROOT / "data" / "snapshots"
RESULTS = ROOT / "data" / "results"
README = SNAPSHOTS / "README.md"
START, END = "<!-- snapshot table: written by scripts/snapshot_table.py -->", "<!-- end of the snapshot table -->"


def endings(episodes: pd.DataFrame) -> str:
    """How a run's evaluation episodes ended: "50 of 50 reach desired_exit and end at the time
    limit (500 decisions)", one clause per (furthest checkpoint, ending) pair, most common first."""
    parts = []
    groups = episodes.groupby(["checkpoint_name", "termination"], sort=False)
    for (checkpoint, termination), group in sorted(groups, key=lambda item: -len(item[1])):
        lengths = sorted(set(group["length"]))
        length = f"{lengths[0]}" if len(lengths) == 1 else f"{lengths[0]} to {lengths[-1]}"
        ending = "at the time limit" if termination == "time_limit" else f"by {termination}"
        parts.append(f"{len(group)} of {len(episodes)} reach {checkpoint} and end {ending} ({length} decisions)")
    return "; ".join(parts)


def _settings(folder: Path) -> dict:
    config = json.loads((folder / "config.json").read_text())
    config.pop("steps", None)
    return config


def later(snapshot: Path) -> str:
    """The same run trained on, in data/results: its budget and goal count; or why there is none."""
    name = snapshot.name.rsplit("-", 1)[0]  # "sac-empty-s0-40k" -> "sac-empty-s0"
    run = RESULTS / name
    if not (run / "summary.json").is_file():
        return f"none: no {name} in data/results"
    if _settings(run) != _settings(snapshot):
        return f"none: data/results/{name} is another run (other settings)"
    summary = json.loads((run / "summary.json").read_text())
    episodes = pd.read_csv(run / "episodes.csv")
    goals = int((episodes["termination"] == "goal").sum())
    return f"{summary['job']['steps'] // 1000}k: goal in {goals} of {len(episodes)}"


def markdown() -> str:
    lines = ["| snapshot | decisions | goal | how its evaluation episodes end (`episodes.csv`) | command | "
             "the same run trained on, in data/results |", "|---|---|---|---|---|---|"]
    for folder in sorted(p for p in SNAPSHOTS.iterdir() if (p / "summary.json").is_file()):
        summary = json.loads((folder / "summary.json").read_text())
        lines.append(f"| {folder.name} | {summary['job']['steps']:,} | {summary['reach']['goal']:.0%} | "
                     f"{endings(pd.read_csv(folder / 'episodes.csv'))} | `{summary.get('command')}` | {later(folder)} |")
    return "\n".join(lines)


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    rewrite_between(README, START, END, "\n" + markdown() + "\n")
    print(f"wrote the snapshot table into {README}")


if __name__ == "__main__":
    main()
