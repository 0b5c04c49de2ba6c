"""The success-rate table (the paper's Table I) from evaluation episodes, with 95 % intervals.

Within one run (one seed) the share of its evaluation episodes reaching a checkpoint gets a
Wilson score interval. Across the seeds of an algorithm, the table reports the mean of the
per-seed shares with a percentile bootstrap interval over seeds (10 000 resamples, seeded);
with a single seed, that seed's Wilson interval.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.experiments.paper import PAPER_TABLE
from drlurban.task.vocabulary import CHECKPOINTS, COLLISION_KINDS, TERMINATIONS

Z95 = 1.959963984540054
BOOTSTRAP_RESAMPLES = 10_000


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denominator = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denominator
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denominator
    # With no success (or no failure) the bound is exactly 0 (or 1); rounding would leave 1e-17.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


def bootstrap_mean(values, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap 95 % interval of the mean of `values`."""
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(resamples, len(values)), replace=True).mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def checkpoint_share(seeds: list[np.ndarray], k: int) -> tuple[float, float, float]:
    """The mean over seeds of the share of episodes reaching checkpoint k (1..5), each seed
    an array of the checkpoint each episode reached, and its 95 % interval: the bootstrap
    over seeds, or with one seed its Wilson interval."""
    shares = [float(np.mean(c >= k)) for c in seeds]
    if len(seeds) == 1:
        lo, hi = wilson(int(np.sum(seeds[0] >= k)), len(seeds[0]))
    else:
        lo, hi = bootstrap_mean(shares)
    return float(np.mean(shares)), lo, hi


def load_runs(results: Path) -> list[dict]:
    """One entry per finished job: its summary, its folder and its per-episode checkpoints."""
    runs = []
    for summary_path in sorted(Path(results).glob("*/summary.json")):
        summary = json.loads(summary_path.read_text())
        episodes = pd.read_csv(summary_path.parent / "episodes.csv")
        runs.append({"summary": summary, "folder": summary_path.parent,
                     "checkpoints": episodes["checkpoint"].to_numpy(dtype=int)})
    return runs


def _groups(runs: list[dict], scenario: str) -> dict[str, list[dict]]:
    """The runs of `scenario` by label: the algorithm's name, followed by the budget when
    the algorithm was trained for more than one ("SAC 40k", "SAC 100k"), in order."""
    by_budget: dict[tuple[str, int], list[dict]] = {}
    for run in runs:
        job = run["summary"]["job"]
        if job["scenario"] == scenario:
            by_budget.setdefault((job["algo"], job.get("steps") or 0), []).append(run)
    budgets = {}
    for algo, _ in by_budget:
        budgets[algo] = budgets.get(algo, 0) + 1
    return {algo.upper() if budgets[algo] == 1 or not steps else f"{algo.upper()} {_decisions(steps)}": group
            for (algo, steps), group in sorted(by_budget.items())}


def curve_folders(runs: list[dict], scenario: str = "dense") -> dict[str, list[Path]]:
    """The run folders of `scenario` under the table's labels, for `plots.learning_curves`."""
    return {label: [run["folder"] for run in group] for label, group in _groups(runs, scenario).items()}


def _decisions(steps) -> str:
    return f"{steps // 1000}k" if steps % 1000 == 0 else f"{steps:,}"


def success_table(runs: list[dict], scenario: str = "dense") -> pd.DataFrame:
    """Rows: checkpoints; per algorithm and training budget: mean share, interval bounds,
    seeds, episodes, decisions (the budget; None where a summary does not say). Runs of
    one algorithm trained for different budgets are never pooled: each budget gets its own
    `label` ("SAC 40k", "SAC 100k"); an algorithm with a single budget is labelled by its
    name alone. `paper`: the paper's Table I, which is of dense traffic only (NaN for the
    empty roundabout, of which the paper gives learning curves alone)."""
    rows = []
    for label, group in _groups(runs, scenario).items():
        job = group[0]["summary"]["job"]
        algo, seeds = job["algo"].upper(), [run["checkpoints"] for run in group]
        for k, name in enumerate(CHECKPOINTS, start=1):
            share, lo, hi = checkpoint_share(seeds, k)
            rows.append({
                "algo": algo, "label": label, "decisions": job.get("steps"), "checkpoint": name, "share": share,
                "low": lo, "high": hi, "seeds": len(seeds), "episodes": int(sum(len(c) for c in seeds)),
                "paper": PAPER_TABLE.get(algo, {}).get(name, np.nan) / 100.0 if scenario == "dense" else np.nan,
            })
    return pd.DataFrame(rows)


def format_table(table: pd.DataFrame) -> str:
    """Markdown: one row per checkpoint; per algorithm and budget "ours [95 % interval]",
    followed by the paper's column after the algorithm's last budget (no paper columns for
    a table without the paper's numbers, as the empty roundabout's)."""
    if table.empty:
        return "(no finished runs)"
    labels = list(dict.fromkeys(table["label"]))
    algo_of = {label: table[table.label == label].algo.iloc[0] for label in labels}
    with_paper = bool(table["paper"].notna().any())
    columns = []  # (header, label, is the paper's)
    for i, label in enumerate(labels):
        columns.append((f"{label} ours [95% CI]", label, False))
        if with_paper and (i + 1 == len(labels) or algo_of[labels[i + 1]] != algo_of[label]):
            columns.append((f"{algo_of[label]} paper", label, True))
    lines = ["| checkpoint | " + " | ".join(c[0] for c in columns) + " |", "|" + "---|" * (1 + len(columns))]
    for name in CHECKPOINTS:
        cells = []
        for _, label, paper in columns:
            row = table[(table.label == label) & (table.checkpoint == name)].iloc[0]
            if paper:
                cells.append("n/a" if np.isnan(row.paper) else f"{row.paper:.0%}")
            else:
                cells.append(f"{row.share:.0%} [{row.low:.0%}, {row.high:.0%}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    runs = []
    for label in labels:
        row = table[table.label == label].iloc[0]
        budget = "" if pd.isna(row.decisions) else f" x {_decisions(int(row.decisions))} decisions"
        runs.append(f"{row.algo}: {int(row.seeds)} seed(s){budget}")
    lines.append(f"\nRuns: {'; '.join(runs)}; 50 evaluation episodes per seed unless stated.")
    return "\n".join(lines)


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
            ends, kinds = summary.get("terminations", {}), summary.get("collision_kinds", {})
            row = {"run": f"{label} s{summary['job']['seed']}", "episodes": len(run["checkpoints"])}
            row.update({f"end: {t}": int(ends.get(t, 0)) for t in TERMINATIONS})
            other = sum(int(n) for t, n in ends.items() if t not in TERMINATIONS)
            if other:
                row["end: other"] = other
            row.update({f"collision: {k}": int(kinds.get(k, 0)) for k in COLLISION_KINDS})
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

