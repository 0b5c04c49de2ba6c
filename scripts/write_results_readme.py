"""Writes data/results/README.md from the shipped runs themselves: the command that made
each run (from its summary.json), each run's budget and training wall-clock (from its
progress.csv), and the tables of `python -m drlurban table --failures` for both scenarios.

    python scripts/write_results_readme.py [--results data/results]

Run it after `python -m drlurban reproduce ...` has published new runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drlurban.experiments.results_table import (failure_table, format_failures, format_table, load_runs, markdown_table,  # noqa: E402
                                    success_table)

ROOT = Path(__file__).resolve().parent.parent

INTRO = """# Shipped results

Written by `python scripts/write_results_readme.py` from the runs in this folder. Made on
2 CPU cores (a torch thread a run) with the shipped VAE (`data/vae/`). A job published with a
smaller budget is trained on from its checkpoint (in `runs/reproduce/full/`) when a command
asks for a larger one, and replaced once its new results are complete; so a run's learning
curve may span several commands, and its row below names the last.

Each folder holds the learning curve (`progress.csv`), one row per evaluation episode
(`episodes.csv`), the agent (`model.pt`), its settings (`config.json`) and `summary.json`
(success at each checkpoint, termination causes, collision kinds, the command). The paper's
settings throughout (each agent's defaults are in its `config.json`); the plan's budget is
200 000 decisions a run. Training seeds: the job's seed; evaluation: 50 episodes on env
seeds derived from 10000 + the job's seed, which no training or tuning run used.
"""

KINDS = """Collision kinds: rear_end = our car ran into a car ahead going its way; hit_from_behind;
side = any other angle (from the relative position and heading at impact)."""


def run_rows(runs: list[dict]) -> pd.DataFrame:
    rows = []
    for run in runs:
        summary = run["summary"]
        progress = pd.read_csv(run["folder"] / "progress.csv")
        seconds = float(progress["wall_time"].iloc[-1])
        rows.append({
            "run": run["folder"].name, "decisions": int(progress["step"].iloc[-1]),
            "training wall-clock [min]": round(seconds / 60, 1),
            "decisions per second": round(progress["step"].iloc[-1] / seconds, 1),
            "goal": f"{summary['reach']['goal']:.0%}", "command": f"`{summary.get('command')}`",
        })
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=ROOT / "data" / "results")
    args = parser.parse_args(argv)
    runs = load_runs(args.results)
    if not runs:
        raise SystemExit(f"no finished runs in {args.results}")
    parts = [INTRO]
    for scenario, title in (("dense", "Dense traffic"), ("empty", "The empty roundabout")):
        if success_table(runs, scenario).empty:
            continue
        parts.append(f"## {title} (`python -m drlurban table --scenario {scenario} --failures`)\n")
        parts.append(format_table(success_table(runs, scenario)) + "\n")
        parts.append(format_failures(failure_table(runs, scenario)) + "\n")
    parts.append(KINDS + "\n")
    parts.append("## The runs\n\nTraining wall-clock: the whole run's, over all the commands that trained it, "
                 "with other runs sharing the 2 cores (`wall_time` in its progress.csv; the evaluations during "
                 "training included, the final 50 episodes not).\n")
    parts.append(markdown_table(run_rows(runs)) + "\n")
    path = args.results / "README.md"
    path.write_text("\n".join(parts))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
