"""The success-rate table (the paper's Table I) from test episodes, with 95 % intervals, and
each share's comparison with the paper's.

Within one run (one seed) the share of its test episodes reaching a checkpoint gets a Wilson
score interval. Across the seeds of an algorithm, the table reports the mean of the per-seed
shares with the two-level bootstrap interval of `drlurban.experiments.statistics` (seeds
resampled, then episodes within each drawn seed; 10 000 resamples, seeded). Beside each share
of dense traffic: "above", "below" or "not distinguishable" at 95 % from the paper's share
(`statistics.compare_with_published`: a bootstrap of the difference, our two-level resample
minus a resample of the paper's 50 trials).

A run whose published agent was selected among its saved agents (`jobs.select_agent`) has two
agents to report: the selected one (`episodes.csv`) and the last one (`last_episodes.csv`);
the table gives both, as `agent` "selected" and "last". A run without a selection published
its last agent, and shows as "last" only.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.experiments.paper import PAPER_TABLE
from drlurban.experiments.statistics import compare_with_published, two_level_interval
from drlurban.task.vocabulary import CHECKPOINTS, COLLISION_KINDS, SCENARIOS, TERMINATIONS

PAPER_TRIALS = 50  # the paper's Table I: 50 trials a cell, one trained model
AGENTS = ("selected", "last")  # which agent of a run: the one chosen on validation, the one at the end of training


def checkpoint_share(seeds: list[np.ndarray], k: int) -> tuple[float, float, float]:
    """The mean over seeds of the share of episodes reaching checkpoint k (1..5), each seed
    an array of the checkpoint each episode reached, and its 95 % interval: the two-level
    bootstrap over seeds and episodes, or with one seed its Wilson interval."""
    return two_level_interval([np.asarray(c) >= k for c in seeds])


def training_seconds(progress_csv: Path, at_step: int | None = None) -> tuple[int, float] | None:
    """(decisions, seconds) of a run's learning curve at its last row (at or before `at_step`),
    or None without one: its training wall-clock, over every command that trained it, the
    evaluations during training included, the final scoring not (`wall_time`)."""
    if not progress_csv.is_file():
        return None
    curve = pd.read_csv(progress_csv, usecols=["step", "wall_time"])
    if at_step is not None:
        curve = curve[curve["step"] <= at_step]
    if curve.empty:
        return None
    return int(curve["step"].iloc[-1]), float(curve["wall_time"].iloc[-1])


def load_runs(results: Path) -> list[dict]:
    """One entry per finished job: its summary, its folder and its per-episode checkpoints
    (`checkpoints`: of the published agent; `last_checkpoints`: of the last agent, where the
    published one was selected among saved agents, else None)."""
    runs = []
    for summary_path in sorted(Path(results).glob("*/summary.json")):
        summary = json.loads(summary_path.read_text())
        episodes = pd.read_csv(summary_path.parent / "episodes.csv")
        last = summary_path.parent / "last_episodes.csv"
        runs.append({"summary": summary, "folder": summary_path.parent,
                     "checkpoints": episodes["checkpoint"].to_numpy(dtype=int),
                     "last_checkpoints": pd.read_csv(last)["checkpoint"].to_numpy(dtype=int) if last.is_file() else None})
    return runs


def agent_episodes(group: list[dict]) -> dict[str, list[np.ndarray]]:
    """The per-seed checkpoints of a group of runs by agent: "selected" and "last" where
    every run has both, else "last" alone (the published episodes are then the last agent's)."""
    if all(run["last_checkpoints"] is not None for run in group):
        return {"selected": [run["checkpoints"] for run in group], "last": [run["last_checkpoints"] for run in group]}
    return {"last": [run["checkpoints"] if run["last_checkpoints"] is None else run["last_checkpoints"] for run in group]}


#: How a row of the plan that goes beyond the paper is labelled after its algorithm's name
VARIANT_LABELS = {"motion": "+ motion (ours)"}


def _groups(runs: list[dict], scenario: str) -> dict[str, list[dict]]:
    """The runs of `scenario` by label: the algorithm's name, then its variant's label for a
    row beyond the paper ("SAC + motion (ours)"), then the budget when the row was trained
    for more than one ("SAC 40k", "SAC 100k"), in order (each algorithm's paper row first)."""
    by_budget: dict[tuple[str, str, int], list[dict]] = {}
    for run in runs:
        job = run["summary"]["job"]
        if job["scenario"] == scenario:
            by_budget.setdefault((job["algo"], job.get("variant") or "", job.get("steps") or 0), []).append(run)
    budgets: dict[tuple[str, str], int] = {}
    for algo, variant, _ in by_budget:
        budgets[algo, variant] = budgets.get((algo, variant), 0) + 1
    groups = {}
    for (algo, variant, steps), group in sorted(by_budget.items()):
        label = _row_name(algo, variant)
        groups[label if budgets[algo, variant] == 1 or not steps else f"{label} {_decisions(steps)}"] = group
    return groups


def curve_folders(runs: list[dict], scenario: str = "dense") -> dict[str, list[Path]]:
    """The run folders of `scenario` under the table's labels, for `plots.learning_curves`."""
    return {label: [run["folder"] for run in group] for label, group in _groups(runs, scenario).items()}


def _per_seed(row) -> str:
    """A table row's test episodes a seed: "50", or "50 on average" where seeds differ."""
    per_seed = row.episodes / row.seeds
    return f"{per_seed:.0f}" if per_seed == int(per_seed) else f"{per_seed:.1f} on average"


def _row_name(algo: str, variant: str) -> str:
    """A row's name without its budget: "SAC", "SAC + motion (ours)"."""
    return algo.upper() + (f" {VARIANT_LABELS.get(variant, '+ ' + variant)}" if variant else "")


def _decisions(steps) -> str:
    return f"{steps // 1000}k" if steps % 1000 == 0 else f"{steps:,}"


def success_table(runs: list[dict], scenario: str = "dense") -> pd.DataFrame:
    """Rows: checkpoints; per row of the plan (`row`: "SAC", "SAC + motion (ours)"), training budget and agent ("selected", "last"): mean
    share, interval bounds, seeds, episodes, decisions (the budget; None where a summary does
    not say). Runs of one algorithm trained for different budgets are never pooled: each
    budget gets its own `label` ("SAC 40k", "SAC 100k"); an algorithm with a single budget is
    labelled by its name alone. `paper`: the paper's Table I, which is of dense traffic only
    (NaN for the empty roundabout, of which the paper gives learning curves alone); where it
    is given, `vs_paper` ("above", "below", "not distinguishable" at 95 %) and the interval of
    ours minus the paper's (`difference_low`, `difference_high`)."""
    rows = []
    for label, group in _groups(runs, scenario).items():
        job = group[0]["summary"]["job"]
        algo = job["algo"].upper()
        for agent, seeds in agent_episodes(group).items():
            for k, name in enumerate(CHECKPOINTS, start=1):
                share, lo, hi = checkpoint_share(seeds, k)
                paper = PAPER_TABLE.get(algo, {}).get(name, np.nan) / 100.0 if scenario == "dense" else np.nan
                row = {"algo": algo, "row": _row_name(algo, job.get("variant") or ""), "label": label, "agent": agent,
                       "decisions": job.get("steps"), "checkpoint": name,
                       "share": share, "low": lo, "high": hi, "seeds": len(seeds),
                       "episodes": int(sum(len(c) for c in seeds)), "paper": paper,
                       "vs_paper": None, "difference_low": np.nan, "difference_high": np.nan}
                if not np.isnan(paper):
                    versus = compare_with_published([c >= k for c in seeds], paper, PAPER_TRIALS)
                    row.update(vs_paper=versus.verdict, difference_low=versus.low, difference_high=versus.high)
                rows.append(row)
    return pd.DataFrame(rows)


def format_table(table: pd.DataFrame) -> str:
    """Markdown: one row per checkpoint; per algorithm, budget and agent "ours [95 % interval]"
    and, where the paper gives the share, how ours compares with it; the paper's column after
    the algorithm's last budget (no paper columns for a table without the paper's numbers, as
    the empty roundabout's)."""
    if table.empty:
        return "(no finished runs)"
    keys = list(dict.fromkeys(zip(table["label"], table["agent"])))
    algo_of = {label: table[table.label == label].algo.iloc[0] for label, _ in keys}
    with_paper = bool(table["paper"].notna().any())
    columns = []  # (header, (label, agent), what: "ours", "versus" or "paper")
    for i, (label, agent) in enumerate(keys):
        columns.append((f"{label} {agent} [95% CI]", (label, agent), "ours"))
        if with_paper:
            columns.append(("vs paper", (label, agent), "versus"))
            if i + 1 == len(keys) or algo_of[keys[i + 1][0]] != algo_of[label]:
                columns.append((f"{algo_of[label]} paper", (label, agent), "paper"))
    lines = ["| checkpoint | " + " | ".join(c[0] for c in columns) + " |", "|" + "---|" * (1 + len(columns))]
    for name in CHECKPOINTS:
        cells = []
        for _, (label, agent), what in columns:
            row = table[(table.label == label) & (table.agent == agent) & (table.checkpoint == name)].iloc[0]
            if what == "paper":
                cells.append("n/a" if np.isnan(row.paper) else f"{row.paper:.0%}")
            elif what == "versus":
                cells.append("n/a" if row.vs_paper is None else row.vs_paper)
            else:
                cells.append(f"{row.share:.0%} [{row.low:.0%}, {row.high:.0%}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    runs = []
    for label in dict.fromkeys(label for label, _ in keys):
        row = table[table.label == label].iloc[0]
        budget = "" if pd.isna(row.decisions) else f" x {_decisions(int(row.decisions))} decisions"
        runs.append(f"{row.row}: {int(row.seeds)} seed(s){budget}, {_per_seed(row)} test episodes a seed")
    lines.append(f"\nRuns: {'; '.join(runs)}. " + NOTES["intervals"])
    if with_paper:
        lines.append("\n" + NOTES["versus"])
    lines.append("\n" + (NOTES["selected"] if "selected" in set(table["agent"]) else NOTES["last_only"]))
    return "\n".join(lines)


NOTES = {
    "intervals": ("Intervals: 95 %, a two-level bootstrap over seeds and then episodes within each seed "
                  "(one seed: Wilson)."),
    "versus": (f"vs paper: ours above, below or not distinguishable from the paper's share at 95 % (a bootstrap of "
               f"the difference: our two-level resample minus a resample of the paper's {PAPER_TRIALS} trials; "
               "the paper's one model carries no spread between seeds)."),
    "selected": ("selected: the agent chosen among those saved in the last half of training by its validation "
                 "episodes (the README's rule); last: the agent at the end of training."),
    "last_only": ("last: the agent at the end of training; these runs saved no other agent, so none was "
                  "selected."),
}


def ending_counts(summaries: list[dict]) -> tuple[dict[str, int], dict[str, int]]:
    """How the evaluation episodes of the runs whose summaries are given ended, added up:
    (count by termination cause, count by collision kind), every cause of `TERMINATIONS`
    and kind of `COLLISION_KINDS` present (0 where none), other causes after them."""
    ends = dict.fromkeys(TERMINATIONS, 0)
    kinds = dict.fromkeys(COLLISION_KINDS, 0)
    for summary in summaries:
        for cause, n in summary.get("terminations", {}).items():
            ends[cause] = ends.get(cause, 0) + int(n)
        for kind, n in summary.get("collision_kinds", {}).items():
            kinds[kind] = kinds.get(kind, 0) + int(n)
    return ends, kinds


def failure_table(runs: list[dict], scenario: str = "dense") -> pd.DataFrame:
    """The failure analysis: per run of `scenario` (rows "SAC 100k s0", in the table's
    order), how its evaluation episodes ended (`TERMINATIONS`) and, of the collisions, how
    many were rear-end (our car ran into one ahead going its way), hit from behind, or at
    another angle (`COLLISION_KINDS`; the episode's `collision_kind`). Endings of any other
    cause are counted in "end: other", a column only present when one occurs."""
    rows = []
    for label, group in _groups(runs, scenario).items():
        for run in sorted(group, key=lambda r: r["summary"]["job"]["seed"]):
            summary = run["summary"]
            ends, kinds = ending_counts([summary])
            row = {"run": f"{label} s{summary['job']['seed']}", "episodes": len(run["checkpoints"])}
            row.update({f"end: {t}": ends[t] for t in TERMINATIONS})
            other = sum(n for t, n in ends.items() if t not in TERMINATIONS)
            if other:
                row["end: other"] = other
            row.update({f"collision: {k}": kinds[k] for k in COLLISION_KINDS})
            rows.append(row)
    failures = pd.DataFrame(rows)
    if "end: other" in failures:
        failures["end: other"] = failures["end: other"].fillna(0).astype(int)
    return failures


def markdown_table(frame: pd.DataFrame) -> str:
    """A data frame as a markdown table, its columns as the header."""
    columns = list(frame.columns)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def format_failures(failures: pd.DataFrame) -> str:
    """Markdown of `failure_table`."""
    return "(no finished runs)" if failures.empty else markdown_table(failures)


def family_runs(runs: list[dict], algo: str, scenario: str) -> list[dict]:
    """The runs of one algorithm (a run family) on `scenario`."""
    return [r for r in runs if r["summary"]["job"]["algo"] == algo and r["summary"]["job"]["scenario"] == scenario]


def family_report(runs: list[dict], algo: str) -> str:
    """What notebooks 04 to 07 print of an algorithm's shipped runs: for every scenario it
    was trained on, its success-rate table beside the paper's and how each run's test
    episodes ended (the failure analysis)."""
    parts = []
    for scenario in sorted(SCENARIOS, key=lambda s: s != "dense"):  # dense traffic (the paper's table) first
        group = family_runs(runs, algo, scenario)
        if group:
            parts.append(f"{scenario} roundabout\n\n{format_table(success_table(group, scenario))}\n\n"
                         f"{format_failures(failure_table(group, scenario))}")
    if not parts:
        return f"No shipped {algo.upper()} results yet: `python -m drlurban reproduce --only {algo}` makes them."
    return "\n\n".join(parts)


def interval_comparison(runs: list[dict], scenario: str = "dense") -> pd.DataFrame:
    """Three intervals of every cell of the `scenario` table (algorithm, agent, checkpoint),
    to show what the two-level bootstrap adds (notebook 09): `seed_low`/`seed_high`, the
    bootstrap of the seeds' shares alone; `two_level_low`/`two_level_high`, the table's;
    `pooled_low`/`pooled_high`, the Wilson interval of all the seeds' episodes pooled as if
    they were one run. `wider`: the two-level interval is at least as wide as the one over
    seeds alone."""
    from drlurban.experiments.statistics import seed_level_interval, wilson

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; accepted: {list(SCENARIOS)}")
    rows = []
    for label, group in _groups(runs, scenario).items():
        for agent, seeds in agent_episodes(group).items():
            for k, name in enumerate(CHECKPOINTS, start=1):
                reached = [np.asarray(c) >= k for c in seeds]
                share, low, high = two_level_interval(reached)
                _, seed_low, seed_high = seed_level_interval(reached)
                pooled_low, pooled_high = wilson(int(sum(r.sum() for r in reached)), int(sum(r.size for r in reached)))
                rows.append({"label": label, "agent": agent, "checkpoint": name, "seeds": len(seeds), "share": share,
                             "seed_low": seed_low, "seed_high": seed_high, "two_level_low": low,
                             "two_level_high": high, "pooled_low": pooled_low, "pooled_high": pooled_high,
                             "wider": bool(high - low >= seed_high - seed_low)})
    return pd.DataFrame(rows)
