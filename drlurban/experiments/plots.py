"""The figures of the results, as the paper draws them: learning curves shaded half a
standard deviation with dashed lines at the return of each checkpoint, the success table
beside the paper's, and the ablations' checkpoint shares with their intervals.

Used by notebooks 08 and 09 and by `scripts/make_result_figures.py` (the README's PNGs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.task.route import CHECKPOINTS


def _error_bars(share: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return np.clip([share - low, high - share], 0, None)


def success_bars(table: pd.DataFrame, axes) -> None:
    """One panel per algorithm of `results_table.success_table`: ours (95 % interval) and
    the paper's share at each checkpoint."""
    x = np.arange(len(CHECKPOINTS))
    for ax, label in zip(np.ravel(axes), dict.fromkeys(table["label"])):
        rows = table[table.label == label].set_index("checkpoint").loc[list(CHECKPOINTS)]
        seeds = int(rows["seeds"].iloc[0])
        ax.bar(x - 0.2, rows["share"], 0.4, yerr=_error_bars(rows["share"], rows["low"], rows["high"]), capsize=3,
               label=f"ours ({seeds} seed{'s' if seeds > 1 else ''})")
        ax.bar(x + 0.2, rows["paper"], 0.4, label="paper")
        ax.set_xticks(x, CHECKPOINTS, rotation=30)
        ax.set_ylim(0, 1)
        ax.set_title(label if pd.isna(rows["decisions"].iloc[0]) else f"{label}, {int(rows['decisions'].iloc[0]):,} decisions")
        ax.legend(fontsize=8)
    np.ravel(axes)[0].set_ylabel("share of evaluation episodes")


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


def ablation_bars(table: pd.DataFrame, axes, questions: dict[str, str] | None = None) -> None:
    """One panel per comparison of `ablations.summary_table`: each variant's share at each
    checkpoint with its 95 % interval."""
    x = np.arange(len(CHECKPOINTS))
    for ax, comparison in zip(np.ravel(axes), dict.fromkeys(table["comparison"])):
        group = table[table.comparison == comparison]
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
        ax.set_title((questions or {}).get(comparison, comparison), fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
