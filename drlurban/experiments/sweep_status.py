"""Where a sweep stands, without training anything: `python -m drlurban reproduce --status` and
`python -m drlurban ablate --status`.

For each job of the sweep: published (its summary under the results folder, at the job's
budget and stream), in progress (the decision of its run folder's committed checkpoint under
the work folder, from which a restarted sweep resumes) or not started; and the hours of
training it has taken (the last `wall_time` of its progress.csv: the evaluations during
training included, the scoring after it not). From the published runs, the pace of a decision
for each algorithm, scenario and budget (their training seconds over their decisions; a budget
with no finished run takes the longest shorter one's) and of
a scored episode (their `score_seconds` over the episodes their scoring drove), and from those
what is still to go: each unfinished job's remaining decisions, and the episodes its scoring
will drive (the selection's validation episodes, the test episodes of the selected and the last
agent). `reference` adds finished runs measured elsewhere (the plan takes the studies' runs of
data/ablations, then the shipped runs of data/results, while it has none of its own). An
estimate only: the pace depends on the machine and on what else it runs. A row of the plan
whose study has not chosen its settings yet is listed as waiting for the study.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from drlurban.agents.run_folder import committed_step
from drlurban.experiments.jobs import Job, candidates, published
from drlurban.experiments.results_table import training_seconds


def job_status(jobs: list[Job], results: Path, work: Path, waiting: dict[str, str] | None = None) -> pd.DataFrame:
    """A row a job: name, algo, scenario, state ("published", "in progress", "not started", or
    "waits for <study>" for a job named in `waiting`, name -> study, that has not started),
    decisions (trained so far: the budget once published, the committed checkpoint's
    decision in progress), steps (the budget) and train_hours (None where not started)."""
    rows = []
    for job in jobs:
        state, decisions, seconds = "not started", 0, None
        if job.name in (waiting or {}):
            state = f"waits for {waiting[job.name]}"
        if published(job, results) is not None:
            state, decisions = "published", job.steps
            measured = training_seconds(Path(results) / job.name / "progress.csv")
            seconds = measured[1] if measured else None
        else:
            run_dir = Path(work) / job.name
            step = committed_step(run_dir) if run_dir.is_dir() else 0
            if step:
                state, decisions = "in progress", step
                measured = training_seconds(run_dir / "progress.csv", at_step=step)  # a resume goes on from there
                seconds = measured[1] if measured else None
        rows.append({"name": job.name, "algo": job.algo, "scenario": job.scenario, "state": state,
                     "decisions": decisions, "steps": job.steps,
                     "train_hours": None if seconds is None else seconds / 3600})
    return pd.DataFrame(rows, columns=["name", "algo", "scenario", "state", "decisions", "steps", "train_hours"])


def _per_group(results_folders: list[Path], measured) -> dict[tuple[str, str, int], tuple[float, int]]:
    """(sum of amounts over sum of counts, runs measured) by (algo, scenario, budget) over the
    finished runs under `results_folders`; `measured(summary, folder)` gives a run's (amount,
    count), or None to leave it out."""
    amounts, counts, runs = {}, {}, {}
    for folder in results_folders:
        for summary_path in sorted(Path(folder).glob("*/summary.json")):
            summary = json.loads(summary_path.read_text())
            job = summary.get("job") or {}
            if not job.get("algo") or not job.get("steps"):
                continue
            value = measured(summary, summary_path.parent)
            if value is None:
                continue
            key = (job["algo"], job["scenario"], int(job["steps"]))
            amounts[key] = amounts.get(key, 0.0) + value[0]
            counts[key] = counts.get(key, 0) + value[1]
            runs[key] = runs.get(key, 0) + 1
    return {key: (amounts[key] / counts[key], runs[key]) for key in amounts if counts[key]}


def pace(results_folders: list[Path]) -> dict[tuple[str, str, int], tuple[float, int]]:
    """(seconds of training a decision, runs measured) by (algo, scenario, budget in decisions),
    over the finished runs (a summary.json and a progress.csv) under `results_folders`."""
    def training(summary, folder):
        measured = training_seconds(folder / "progress.csv")
        return (measured[1], measured[0]) if measured and measured[0] > 0 else None

    return _per_group(results_folders, training)


def episodes_to_score(job: Job) -> int:
    """The episodes `jobs.score_and_choose` drives for `job` at most: each candidate's
    validation episodes and the test episodes of the selected and of the last agent, or the
    `episodes` of a job without a selection."""
    saved = [(step, Path()) for step in range(job.agent_every, job.steps + 1, job.agent_every)]
    pool = candidates(saved, job.steps, Path()) if job.stream == "test" else []
    return len(pool) * job.selection_episodes + 2 * job.episodes if len(pool) >= 2 else job.episodes


def episodes_scored(summary: dict) -> int:
    """The episodes a published job's scoring drove (its summary.json)."""
    selection = summary.get("selection")
    if not selection:
        return int(summary["episodes"])
    last = 0 if selection["selected_step"] == summary["job"]["steps"] else int(summary["last"]["episodes"])
    return len(selection["candidates"]) * int(selection["episodes"]) + int(summary["episodes"]) + last


def scoring_pace(results_folders: list[Path]) -> dict[tuple[str, str, int], tuple[float, int]]:
    """(seconds of scoring an episode, runs measured) by (algo, scenario, budget), over the
    finished runs under `results_folders` whose summary records its scoring time
    (`score_seconds`: the runs published since it is recorded)."""
    def scoring(summary, folder):
        return (float(summary["score_seconds"]), episodes_scored(summary)) if "score_seconds" in summary else None

    return _per_group(results_folders, scoring)


def _first_measured(measure, folders: tuple) -> dict:
    """`measure`'s result per group from the first of `folders` that has runs of the group."""
    found = {}
    for folder in folders:
        for key, (rate, n) in measure([Path(folder)]).items():
            found.setdefault(key, (rate, n, str(folder)))
    return found


def _with_shorter_budgets(found: dict, keys) -> dict:
    """`found` (a measure by (algo, scenario, budget)) with each of `keys` that has no run of its
    own budget given the measure of the longest shorter budget of its algorithm and scenario
    (a 300k run at the pace of the 200k ones), its source marked with that budget."""
    filled = dict(found)
    for algo, scenario, steps in keys:
        if (algo, scenario, steps) in found:
            continue
        shorter = [k for k in found if k[:2] == (algo, scenario) and k[2] < steps]
        if shorter:
            budget = max(k[2] for k in shorter)
            rate, n, where = found[(algo, scenario, budget)]
            filled[(algo, scenario, steps)] = (rate, n, f"{where}, of {budget:,} decisions")
    return filled


def sweep_status(jobs: list[Job], results: Path, work: Path, reference: tuple[Path, ...] = (),
                 workers: int = 2, waiting: dict[str, str] | None = None) -> tuple[pd.DataFrame, list[str]]:
    """`job_status`'s table with `hours_to_go`, the training still to go at the `pace` of the
    sweep's own published runs, else of the first of the `reference` folders with runs of the
    same algorithm, scenario and budget (none of that budget: of the longest shorter one), and
    `score_hours`, the scoring of an unpublished job (`episodes_to_score` at the `scoring_pace`
    found the same way); None where no run measures it. Also the summary lines `format_status`
    prints (the wall-clock to go with `workers` runs at a time)."""
    table = job_status(jobs, results, work, waiting)
    folders = (results, *reference)
    keys = [(r.algo, r.scenario, r.steps) for r in table.itertuples()]
    rates = _with_shorter_budgets(_first_measured(pace, folders), keys)
    scoring = _with_shorter_budgets(_first_measured(scoring_pace, folders), keys)
    table["hours_to_go"] = [(row.steps - row.decisions) * rates[key][0] / 3600 if key in rates else None
                            for row, key in zip(table.itertuples(), keys)]
    table["score_hours"] = [0.0 if row.state == "published" else
                            (episodes_to_score(job) * scoring[key][0] / 3600 if key in scoring else None)
                            for row, key, job in zip(table.itertuples(), keys, jobs)]
    counts = table["state"].value_counts()
    lines = [f"{counts.get('published', 0)} of {len(table)} jobs published, {counts.get('in progress', 0)} in progress, "
             f"{counts.get('not started', 0)} not started"
             + "".join(f", {n} {state}" for state, n in counts.items() if state.startswith("waits for")),
             f"training so far: {table['train_hours'].sum():.1f} core-hours (the published jobs "
             f"{table.loc[table.state == 'published', 'train_hours'].sum():.1f})"]
    unfinished = table[table.state != "published"]
    if len(unfinished):
        groups = sorted({(r.algo, r.scenario, r.steps) for r in unfinished.itertuples()})
        summary = to_go(table, workers)
        lines.append(summary + (":" if summary.startswith("to go: not estimated") else
                                ", at the pace of finished runs (an estimate: it depends on the machine and on what else "
                                "runs):"))
        for key in groups:
            group = f"  {key[0]} on {key[1]}, {key[2]:,} decisions: "
            if key in rates:
                rate, n, where = rates[key]
                training = f"training {rate:.4f} s a decision ({n} run{'s' * (n > 1)} of {where})"
            else:
                training = "training not counted (no finished run of that budget or a shorter one)"
            if key in scoring:
                rate, n, where = scoring[key]
                scored = f"scoring {rate:.2f} s an episode ({n} run{'s' * (n > 1)} of {where})"
            else:
                scored = "scoring not counted (no run that recorded its scoring time)"
            lines.append(group + training + "; " + scored)
    return table, lines


def to_go(table: pd.DataFrame, workers: int = 2) -> str:
    """One line on what `sweep_status`'s table has still to go: the core-hours of training and
    scoring of its unfinished jobs (and the wall-clock with `workers` runs at a time), or that
    nothing measures them."""
    unfinished = table[table.state != "published"]
    if unfinished.empty:
        return "nothing to go"
    if unfinished["hours_to_go"].isna().all() and unfinished["score_hours"].isna().all():
        return "to go: not estimated, no finished run measures these jobs' groups"
    train, score = unfinished["hours_to_go"].sum(), unfinished["score_hours"].sum()
    partly = {name: " (some not counted)" if unfinished[name].isna().any() else "" for name in ("hours_to_go", "score_hours")}
    return (f"to go: about {train + score:.1f} core-hours (about {(train + score) / workers:.1f} hours with {workers} runs "
            f"at a time): training {train:.1f}{partly['hours_to_go']}, scoring {score:.1f}{partly['score_hours']}")


def format_status(table: pd.DataFrame, lines: list[str]) -> str:
    """The table, a line a job, and the summary lines under it."""
    def hours(values):
        return ["" if h is None or pd.isna(h) else f"{h:.2f}" for h in values]

    shown = pd.DataFrame({"job": table["name"], "state": table["state"],
                          "decisions": [f"{d:,} of {s:,}" for d, s in zip(table.decisions, table.steps)],
                          "training [h]": hours(table.train_hours), "training to go [h]": hours(table.hours_to_go),
                          "scoring [h]": hours(table.score_hours)})
    return shown.to_string(index=False) + "\n\n" + "\n".join(lines)
