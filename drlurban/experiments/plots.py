"""The figures of the results, as the paper draws them: learning curves shaded half a
standard deviation with dashed lines at the return of each checkpoint, the success table
beside the paper's, and the ablations' checkpoint shares with their intervals. The error bars
are the tables' 95 % intervals: over several seeds the two-level bootstrap of
`drlurban.experiments.statistics` (seeds, then episodes within each seed), for one seed Wilson.

Used by notebooks 04 to 09 and by `scripts/make_result_figures.py` (the README's PNGs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.task.vocabulary import CHECKPOINTS, SCENARIOS


def _error_bars(share: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return np.clip([share - low, high - share], 0, None)


def success_bars(table: pd.DataFrame, axes) -> None:
    """One panel per algorithm and budget of `results_table.success_table`: ours at each
    checkpoint with its 95 % interval, one bar per agent ("selected", "last"), and the
    paper's share where it gives one."""
    x = np.arange(len(CHECKPOINTS))
    for ax, label in zip(np.ravel(axes), dict.fromkeys(table["label"])):
        group = table[table.label == label]
        agents = list(dict.fromkeys(group["agent"]))
        paper = group[group.agent == agents[0]].set_index("checkpoint").loc[list(CHECKPOINTS), "paper"]
        bars = len(agents) + int(paper.notna().any())
        width = 0.8 / bars
        for j, agent in enumerate(agents):
            rows = group[group.agent == agent].set_index("checkpoint").loc[list(CHECKPOINTS)]
            seeds = int(rows["seeds"].iloc[0])
            ax.bar(x + (j - (bars - 1) / 2) * width, rows["share"], width, capsize=3,
                   yerr=_error_bars(rows["share"], rows["low"], rows["high"]),
                   label=f"ours, {agent} agent ({seeds} seed{'s' if seeds > 1 else ''})")
        if paper.notna().any():
            ax.bar(x + (bars - 1) / 2 * width, paper, width, label="paper")
        ax.set_xticks(x, CHECKPOINTS, rotation=30)
        ax.set_ylim(0, 1)
        decisions = group["decisions"].iloc[0]
        ax.set_title(label if pd.isna(decisions) else f"{label}, {int(decisions):,} decisions")
        ax.legend(fontsize=8)
    np.ravel(axes)[0].set_ylabel("share of test episodes")


def learning_curves(folders: dict[str, list[Path]], ax, marks: dict[str, float] | None = None) -> None:
    """Evaluation return against decisions, the mean over each label's seeds (run folders
    with a progress.csv), shaded half a standard deviation: within the run's evaluation
    episodes for one seed, over the seeds' means for several. Dashed lines: `marks`,
    the return of an episode that stops at each checkpoint."""
    for label, runs in folders.items():
        curves = [pd.read_csv(Path(f) / "progress.csv") for f in runs]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        steps = curves[0]["step"].to_numpy()[:n]
        returns = np.array([c["eval_return_mean"].to_numpy()[:n] for c in curves])
        mean = returns.mean(axis=0)
        spread = curves[0]["eval_return_std"].to_numpy()[:n] if len(curves) == 1 else returns.std(axis=0)
        ax.plot(steps, mean, label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
        ax.fill_between(steps, mean - spread / 2, mean + spread / 2, alpha=0.2)
    for name, value in (marks or {}).items():
        ax.axhline(value, ls="--", lw=0.8, c="gray")
        ax.text(ax.get_xlim()[0], value, name, fontsize=7, va="bottom")
    ax.set(xlabel="decisions", ylabel="evaluation return")
    ax.legend(fontsize=7)


def progress_curve(run_dir, ax=None, title: str = "live run, shaded: half a standard deviation"):
    """One run's evaluation return during training (its progress.csv), shaded half the
    standard deviation over its evaluation episodes: the live runs of notebooks 04 to 07."""
    import matplotlib.pyplot as plt

    curve = pd.read_csv(Path(run_dir) / "progress.csv")
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3))
    mean, half = curve["eval_return_mean"], curve["eval_return_std"] / 2
    ax.plot(curve["step"], mean, marker="o")
    ax.fill_between(curve["step"], mean - half, mean + half, alpha=0.3)
    ax.set(xlabel="decisions", ylabel="evaluation return", title=title)
    return ax


def family_curves(runs: list[dict], algo: str, marks: dict[str, dict[str, float]] | None = None):
    """An algorithm's shipped learning curves (a run family), one panel per scenario it was
    trained on: `learning_curves` (the mean over seeds, shaded half a standard deviation)
    with the dashed returns of an episode that stops at each checkpoint (`marks[scenario]`,
    data/checkpoint_returns.json). Returns the figure, or None without runs."""
    import matplotlib.pyplot as plt

    from drlurban.experiments.results_table import curve_folders, family_runs

    scenarios = [s for s in sorted(SCENARIOS, key=lambda s: s != "dense") if family_runs(runs, algo, s)]  # dense first
    if not scenarios:
        return None
    fig, axes = plt.subplots(1, len(scenarios), figsize=(6 * len(scenarios), 3.5), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios):
        learning_curves(curve_folders(family_runs(runs, algo, scenario), scenario), ax, (marks or {}).get(scenario))
        ax.set_title(f"{algo.upper()}, {scenario} roundabout")
    fig.tight_layout()
    return fig


def ablation_bars(table: pd.DataFrame, axes, questions: dict[str, str] | None = None) -> None:
    """One panel per comparison and stream of `ablations.summary_table`: each variant's share
    at each checkpoint with its 95 % interval; the title names the stream of the episodes."""
    x = np.arange(len(CHECKPOINTS))
    for ax, (comparison, stream) in zip(np.ravel(axes), dict.fromkeys(zip(table["comparison"], table["stream"]))):
        group = table[(table.comparison == comparison) & (table.stream == stream)]
        width = 0.8 / len(group)
        for j, (_, row) in enumerate(group.iterrows()):
            share = np.array([row[c] for c in CHECKPOINTS])
            low = np.array([row[c + "_low"] for c in CHECKPOINTS])
            high = np.array([row[c + "_high"] for c in CHECKPOINTS])
            label = row["variant"] + (" (paper)" if row["paper_setting"] else "") + f", {row['seeds']} seeds"
            ax.bar(x + (j - (len(group) - 1) / 2) * width, share, width, yerr=_error_bars(share, low, high),
                   capsize=2, label=label)
        ax.set_xticks(x, CHECKPOINTS)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("share")
        ax.set_title(f"{(questions or {}).get(comparison, comparison)} ({stream} episodes)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
