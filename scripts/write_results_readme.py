"""Writes data/results/README.md from the shipped runs themselves: the command that made
each run (from its summary.json), each run's budget and training wall-clock (from its
progress.csv), and the tables of `python -m drlurban table --failures` for both scenarios;
and, for data/results, the results block of the project's README.md (between README_BEGIN
and README_END): the table beside the paper's, what it says cell by cell and how the test
episodes ended (drlurban.experiments.findings), so that no result there is typed by hand.

    python scripts/write_results_readme.py [--results data/results] [--readme README.md]

Run it after `python -m drlurban reproduce ...` has published new runs. The head follows the
runs: the plan's (each published a selected agent) get the retrained table's, "in progress"
until every job of the plan is there (`--retraining`: the plan's folder, data/retraining, while
it fills), the shipped runs of the CPU-budget VAE theirs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drlurban.experiments import findings  # noqa: E402
from drlurban.experiments.marked_text import replace_between  # noqa: E402
from drlurban.experiments.results_table import (failure_table, format_failures, format_table, load_runs,  # noqa: E402
                                                 markdown_table, success_table, training_seconds)

ROOT = Path(__file__).resolve().parent.parent

RETRAINING_HEAD = """# The retrained table{progress}

Written by `{command}` from the runs in this folder:
the plan of `python -m drlurban reproduce` (the README's "Reproducing the paper";
`drlurban/experiments/reproduce.py`){replaces}.
Made on 2 CPU cores (a torch thread a run) with the VAE of the paper's budget
(`data/vae-paper/`; its SHA-256 in each run's `config.json`). What the paper leaves open came
from the validation-stream studies of `data/ablations/` (`ablations.choose`): {choices}.
A row's seeds so far are in the line under each table; the plan's are {seeds} seeds a row on
dense traffic, {test_episodes} test episodes a seed, {budgets} (`budgets.DENSE_STEPS`: the README's
"How long each run trains").

Each folder holds the learning curve (`progress.csv`), one row per test episode of the
selected agent (`episodes.csv`) and of the last one (`last_episodes.csv`), the selected agent
(`model.pt`), its settings (`config.json`) and `summary.json` (success at each checkpoint,
termination causes, collision kinds, the candidates' validation scores, the command).
"""

#: INTRO's sentence about the shipped runs alone, left out of the retrained table's README.
SHIPPED_ONLY = """ The shipped runs saved no agent during training, so they show their last agent only
("last" in the tables)."""

INTRO = """# Shipped results

Written by `python scripts/write_results_readme.py` from the runs in this folder. Made on
2 CPU cores (a torch thread a run) with the shipped VAE (`data/vae/`). A job published with a
smaller budget is trained on from its checkpoint (in `runs/reproduce/full/`) when a command
asks for a larger one, and replaced once its new results are complete; so a run's learning
curve may span several commands, and its row below names the last.

Each folder holds the learning curve (`progress.csv`), one row per test episode
(`episodes.csv`), the agent (`model.pt`), its settings (`config.json`) and `summary.json`
(success at each checkpoint, termination causes, collision kinds, the command). The paper's
settings where it gives one, ours where it gives none (DDQN's discount, loss and steering
levels, SAC's temperature: the README's agents section; each run's settings are in its
`config.json`); each run's budget is in the table of the runs, below.

## Episode streams

Three disjoint streams of episodes (`drlurban/task/vocabulary.py`): training (a run's own
episodes and its evaluations during training, on the job's seed), validation (stream 2 on the
job's seed: every choice of settings, variants, ablation comparisons and which saved agent is
published) and test (stream 1 on 10000 + the job's seed: this table only). The tables below
are of the test episodes (how many a seed: the line under each table).

Which earlier decisions read these test episodes. The streams were defined after the shipped
runs, and before that the test episodes were the only held-out ones; so:
- DDQN's first runs, with discrete steering of ±0.2 rad and the plain squared TD error, were
  scored on them (they hardly passed the first exit), and that result led to both changes
  (±0.3 rad, the Huber loss); the changes were checked with the route follower and on the
  Q values during training, not on these episodes.
- The gamma-0.99 DDQN runs were scored and published on them before gamma 0.95 replaced 0.99.
  The choice itself was made on the evaluations during training (the README's DDQN paragraph
  has both sets of numbers), but the test numbers of 0.99 had been read.
- Every shipped ablation run (`data/ablations/`) was scored on them; no default was changed on
  an ablation's account, but their numbers were read. The ablations are now scored on the
  validation stream, and the shipped ones are to be trained again (`data/ablations/README.md`).
- The DDQN variants tried and not kept (five steering levels, the velocity-aware bird-view,
  the squared error with gamma 0.95, the dueling head, 3-step targets) were compared on the
  evaluations during training, not on these episodes.

## Intervals and the comparison with the paper

A single run's share has its Wilson interval; a share pooled over seeds has a two-level
bootstrap interval (resample the seeds, then the episodes within each drawn seed; 10 000
resamples; `drlurban/experiments/statistics.py`). "vs paper" says whether ours is above, below
or not distinguishable from the paper's share at 95 %, by a bootstrap of the difference: our
two-level resample minus a resample of the paper's 50 trials, two-sided. The paper scored one
trained model, so its spread between seeds is not in the test, and its 0 % cells have no spread
at all. How many seeds a comparison needs: `power.md` (`python scripts/power.py`).

## The selected agent and the last one

From now on a run saves its agent every 20 000 decisions, and after training the agents saved
in the last half (at or after 100 000 of 200 000 decisions, 150 000 of 300 000; the last one included) are scored
on 50 validation episodes each; the one with the highest goal share is published as
`model.pt` (ties: the higher share at the checkpoint before it, from the desired exit back to
the entrance; then the later agent). It is scored on the test episodes once, and so is the last
agent, beside it (`last_episodes.csv`, `summary.json`'s `last`; the candidates' validation
scores in its `selection`). This rule was written before any test number of such a run
existed.""" + SHIPPED_ONLY + "\n"

KINDS = """Collision kinds: rear_end = our car ran into a car ahead going its way; hit_from_behind =
a car ran into ours from behind; side = any other angle (from the relative position and heading at impact)."""


def plan_runs(runs: list[dict]) -> bool:
    """Whether `runs` are the plan's: each published a selected agent (the shipped runs of the
    CPU-budget VAE saved none)."""
    return all("selection" in run["summary"] for run in runs)


def plan_complete(runs: list[dict]) -> bool:
    """Whether every job of the plan is among `runs` (False while a study has not chosen yet)."""
    from drlurban.experiments import ablations, reproduce

    try:
        jobs = reproduce.plan(choices=reproduce.study_choices(ROOT / ablations.RESULTS))
    except reproduce.StudyUnfinished:
        return False
    return {job.name for job in jobs} <= {run["folder"].name for run in runs}


def retraining_head(runs: list[dict], results: Path) -> str:
    """The retrained table's head: the plan's seeds and episodes, the studies' choices; "in
    progress" until every job of the plan is in `results`."""
    from drlurban.experiments import ablations, budgets, reproduce

    shipped = results.resolve() == (ROOT / "data" / "results").resolve()
    command = "python scripts/write_results_readme.py" + ("" if shipped else f" --results {results}")
    chosen = reproduce.study_choices(ROOT / ablations.RESULTS)  # wherever the script is run from
    choices = "; ".join(f"{study}: {choice or 'not chosen yet (unfinished)'}" for study, choice in chosen.items())
    longer = [f"{n:,} for {row} on dense traffic".replace(",", " ") for row, n in budgets.DENSE_STEPS.items()
              if n != budgets.BASE_STEPS]
    budget = f"{budgets.BASE_STEPS:,} decisions a run".replace(",", " ") + "".join(f", {text}" for text in longer)
    return RETRAINING_HEAD.format(choices=choices, seeds=reproduce.PLAN_SEEDS, test_episodes=reproduce.TEST_EPISODES,
                                  budgets=budget, command=command,
                                  progress="" if plan_complete(runs) else " (in progress)",
                                  replaces="" if shipped else ", which replaces `data/results/` once every run is here")


README_BEGIN = "<!-- results: written by `python scripts/write_results_readme.py` from data/results; not by hand -->"
README_END = "<!-- end of the results written by scripts/write_results_readme.py -->"


def readme_results(runs: list[dict]) -> str:
    """The README's results block: the dense table beside the paper's, what it says at each
    checkpoint (`findings.paper_summary`), how the test episodes ended (`findings.failure_sentences`)
    and the empty roundabout's table, each from `runs`."""
    dense, empty = success_table(runs, "dense"), success_table(runs, "empty")
    lines = [README_BEGIN, "", "Dense traffic, the paper's Table I beside ours (`python -m drlurban table`; the test "
             "stream, below):", "", format_table(dense), "",
             "What it says, algorithm by algorithm (`drlurban.experiments.findings`; notebook 09 prints it cell by cell):", ""]
    lines += [f"- {sentence}" for sentence in findings.paper_summary(findings.paper_findings(dense))]
    lines += ["", AIMS, ""]
    lines += [f"- {sentence}" for sentence in aim_sentences(runs)]
    lines += ["", "How the test episodes ended (`python -m drlurban table --failures`; rear-end: our car ran into a car "
              "ahead going its way, hit from behind: a car ran into ours, side: any other angle):", ""]
    lines += [f"- {sentence}" for sentence in findings.failure_sentences(findings.failure_findings(failure_table(runs, "dense")))]
    if not empty.empty:
        lines += ["", "The empty roundabout (`python -m drlurban table --scenario empty --failures`; no paper column: the "
                  "paper gives no table for it):", "", format_table(empty), "", format_failures(failure_table(runs, "empty"))]
    return "\n".join(lines + ["", README_END])


AIMS = ("The table above against the aims of the retraining (`findings.PLAN_GOALS`, written before the retrained "
        "table's test episodes are read; "
        "notebook 09 prints the same):")


def aim_sentences(runs: list[dict]) -> list[str]:
    """`findings.plan_goal_sentences` of `runs`: each aim of the retraining, met or not, and why."""
    return findings.plan_goal_sentences(findings.plan_goal_findings(success_table(runs, "dense"),
                                                                    failure_table(runs, "empty")))


def replace_block(text: str, block: str, where: str) -> str:
    """`text` with the part from README_BEGIN to README_END replaced by `block` (which holds
    both); a text without exactly one such part is refused, naming `where`."""
    try:
        return replace_between(text, README_BEGIN, README_END, block[len(README_BEGIN):-len(README_END)], where)
    except ValueError as error:
        raise SystemExit(f"{error}, around its results") from None


def run_rows(runs: list[dict]) -> pd.DataFrame:
    rows = []
    for run in runs:
        summary = run["summary"]
        decisions, seconds = training_seconds(run["folder"] / "progress.csv")
        rows.append({
            "run": run["folder"].name, "decisions": decisions,
            "training wall-clock [min]": round(seconds / 60, 1),
            "decisions per second": round(decisions / seconds, 1),
            "goal": f"{summary['reach']['goal']:.0%}", "command": f"`{summary.get('command')}`",
        })
    return pd.DataFrame(rows)


def totals(runs: list[dict]) -> str:
    """The sweep's cost in one sentence: its runs' training wall-clock summed (each run on one
    core, beside another run), and their scoring where the summaries record it."""
    training = sum(training_seconds(run["folder"] / "progress.csv")[1] for run in runs) / 3600
    scored = [float(run["summary"]["score_seconds"]) for run in runs if "score_seconds" in run["summary"]]
    scoring = (f"; scoring {sum(scored) / 3600:.1f} hours more, over the {len(scored)} run(s) that record it "
               "(`score_seconds`)" if scored else "; no run records its scoring time")
    return (f"In all, {len(runs)} runs: {training:.1f} hours of training wall-clock summed over the runs, one core "
            f"each{scoring}.")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=None,
                        help="default data/results (data/retraining with --retraining)")
    parser.add_argument("--retraining", action="store_true", help="the retrained table in progress: --results "
                                                                     "data/retraining")
    parser.add_argument("--readme", type=Path, default=None,
                        help="the README whose results block to rewrite (default: the project's README.md for "
                             "data/results, none for other folders)")
    args = parser.parse_args(argv)
    results = args.results or ROOT / "data" / ("retraining" if args.retraining else "results")
    runs = load_runs(results)
    if not runs:
        raise SystemExit(f"no finished runs in {results}")
    streams = INTRO[INTRO.index("## Episode streams"):].replace(SHIPPED_ONLY, "")
    # the plan's runs (each with a selected agent) get the retrained table's head, wherever they are
    parts = [retraining_head(runs, results) + "\n" + streams if plan_runs(runs) else INTRO]
    for scenario, title in (("dense", "Dense traffic"), ("empty", "The empty roundabout")):
        if success_table(runs, scenario).empty:
            continue
        parts.append(f"## {title} (`python -m drlurban table --scenario {scenario} --failures`)\n")
        parts.append(format_table(success_table(runs, scenario)) + "\n")
        parts.append(format_failures(failure_table(runs, scenario)) + "\n")
    parts.append("## The aims\n\n" + AIMS + "\n\n" + "\n".join(f"- {line}" for line in aim_sentences(runs)) + "\n")
    parts.append(KINDS + "\n")
    parts.append("## The runs\n\nTraining wall-clock: the whole run's, over all the commands that trained it, "
                 "with other runs sharing the 2 cores (`wall_time` in its progress.csv; the evaluations during "
                 "training included, the final scoring not).\n")
    parts.append(totals(runs) + "\n")
    parts.append(markdown_table(run_rows(runs)) + "\n")
    path = results / "README.md"
    path.write_text("\n".join(parts))
    print(f"wrote {path}")
    readme = args.readme or (ROOT / "README.md" if results.resolve() == (ROOT / "data" / "results").resolve() else None)
    if readme is not None:
        readme.write_text(replace_block(readme.read_text(), readme_results(runs), str(readme)))
        print(f"wrote the results of {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
