"""Compare runs by the evaluations made during their training (their progress.csv).

    python scripts/compare_learning_curves.py data/results/ddqn-dense-s0 runs/ddqn-diag/steer5-s0 --block 25000 --until 100000

Prints, for each run and each block of `--block` decisions, the mean of the evaluations in
that block: return, the share of evaluation episodes reaching each checkpoint, and the mean Q
where the run logs it. These evaluations use the training seed's own evaluation episodes
(never the held-out seeds of the success table), so comparing settings on them tunes nothing
on the table's episodes. Runs of the same seed are evaluated on the same episodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from drlurban.task.route import CHECKPOINTS


def block_means(run: Path, block: int, until: int | None) -> pd.DataFrame:
    path = Path(run) / "progress.csv"
    if not path.exists():
        raise SystemExit(f"{run}: no progress.csv (is it a run folder?)")
    curve = pd.read_csv(path)
    if until is not None:
        curve = curve[curve["step"] <= until]
    columns = ["eval_return_mean"] + [f"reach_{c}" for c in CHECKPOINTS] + (["q_mean"] if "q_mean" in curve else [])
    upper = ((curve["step"] - 1) // block + 1) * block
    means = curve.groupby(upper)[columns].mean()
    means.index.name = "decisions up to"
    means.insert(0, "evaluations", curve.groupby(upper).size())
    return means


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run folders holding a progress.csv")
    p.add_argument("--block", type=int, default=25_000, help="decisions a block (default 25000)")
    p.add_argument("--until", type=int, default=None, help="ignore evaluations after this many decisions")
    args = p.parse_args(argv)
    if args.block < 1:
        raise SystemExit(f"--block must be a positive number of decisions, got {args.block}")
    pd.set_option("display.width", 200)
    for run in args.runs:
        means = block_means(run, args.block, args.until)
        print(f"\n{run}")
        print(means.rename(columns=lambda c: c.removeprefix("reach_")).round(2).to_string())
        print("all: " + ", ".join(f"{c.removeprefix('reach_')} {means[c].mul(means['evaluations']).sum() / means['evaluations'].sum():.2f}"
                                   for c in means.columns[1:]))


if __name__ == "__main__":
    main()
