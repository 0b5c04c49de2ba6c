"""Write the plan's training budgets, and the learning curves they were read from, into the README.

    python scripts/budget_table.py             # the README's table from data/budgets/evidence.csv
    python scripts/budget_table.py --extract   # first (re)write evidence.csv from the runs it names

Applies `drlurban.experiments.budgets.RULE` to what it read of the runs of `budgets.EVIDENCE`
(`budgets.EVIDENCE_FILE`: each evaluation of their learning curves between 100k and 200k
decisions) and replaces the text between the README's two budget markers with the table: each
run's goal share in the two windows, the rise and its interval, beside the budget each row of the
plan trains on dense traffic (`budgets.DENSE_STEPS`). A row whose budget is not the rule's verdict
is refused, so the README cannot show a decision its evidence does not give. `--extract` refuses
a run that is no longer the one read (a run of another budget: the shipped TD3 runs, once the
retrained table replaces data/results; their curves stay in the evidence file and in git history).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from drlurban.experiments import budgets  # noqa: E402
from drlurban.experiments.marked_text import rewrite_between  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
START, END = "<!-- budgets: written by scripts/budget_table.py -->", "<!-- end of the budgets -->"


def checked_markdown(evidence) -> str:
    rises = {row: budgets.late_rise(evidence, row) for row in budgets.EVIDENCE}
    for row, rise in rises.items():
        verdict = budgets.rule_steps(rise)
        if verdict != budgets.DENSE_STEPS[row]:
            raise SystemExit(f"row {row!r}: the rule gives {verdict:,} decisions on dense traffic, "
                             f"budgets.DENSE_STEPS says {budgets.DENSE_STEPS[row]:,}")
    return budgets.markdown(rises)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--extract", action="store_true", help=f"rewrite {budgets.EVIDENCE_FILE} from the runs first")
    args = parser.parse_args(argv)
    path = ROOT / budgets.EVIDENCE_FILE
    if args.extract:
        try:
            evidence = budgets.extract_evidence(ROOT)
        except (ValueError, FileNotFoundError) as error:
            raise SystemExit(f"{error}; {budgets.EVIDENCE_FILE} is left as it is") from None
        path.parent.mkdir(parents=True, exist_ok=True)
        evidence.to_csv(path, index=False)
        print(f"wrote {len(evidence)} evaluations of {evidence['run'].nunique()} runs into {path}")
    rewrite_between(README, START, END, "\n" + checked_markdown(budgets.read_evidence(path)) + "\n")
    print(f"wrote the budgets into {README}")


if __name__ == "__main__":
    main()
