"""Make the README's result figures from the shipped results.

    python scripts/make_result_figures.py

docs/success_table.png: ours beside the paper's Table I (data/results, dense traffic);
docs/learning_curves.png: the evaluation return of each algorithm over training, as the paper
draws it (data/results; dashed: data/checkpoint_returns.json);
docs/learning_curves_empty.png: the same on the empty roundabout, with the DDPG front-view
baseline;
docs/ablations.png: each comparison of data/ablations, on the stream its runs were scored on.
Nothing is trained or evaluated here: the figures draw the shipped files.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from drlurban.experiments import plots  # noqa: E402
from drlurban.experiments.ablations import COMPARISONS, summary_table  # noqa: E402
from drlurban.experiments.results_table import curve_folders, load_runs, success_table  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def main() -> None:
    results = ROOT / "data" / "results"
    runs = load_runs(results)
    table = success_table(runs, "dense")
    labels = list(dict.fromkeys(table["label"]))
    fig, axes = plt.subplots(1, len(labels), figsize=(4.5 * len(labels), 3.6), squeeze=False)
    plots.success_bars(table, axes)
    fig.suptitle("Share of test episodes reaching each checkpoint, dense traffic "
                 "(95 % intervals: two-level bootstrap over seeds and episodes)")
    fig.tight_layout()
    fig.savefig(DOCS / "success_table.png", dpi=80)

    marks = json.loads((ROOT / "data" / "checkpoint_returns.json").read_text())["dense"]
    fig, ax = plt.subplots(figsize=(8, 4))
    plots.learning_curves(curve_folders(runs, "dense"), ax, marks)
    ax.set_title("Evaluation return during training, dense traffic (shaded: half a standard deviation)")
    fig.tight_layout()
    fig.savefig(DOCS / "learning_curves.png", dpi=80)

    empty = curve_folders(runs, "empty")
    if empty:
        fig, ax = plt.subplots(figsize=(8, 4))
        plots.learning_curves(empty, ax, json.loads((ROOT / "data" / "checkpoint_returns.json").read_text())["empty"])
        ax.set_title("Evaluation return during training, empty roundabout (DDPG: front-view pixels)")
        fig.tight_layout()
        fig.savefig(DOCS / "learning_curves_empty.png", dpi=80)

    ablations = summary_table(ROOT / "data" / "ablations")
    if not ablations.empty:
        panels = len(set(zip(ablations["comparison"], ablations["stream"])))
        fig, axes = plt.subplots(panels, 1, figsize=(9, 2.4 * panels), squeeze=False)
        plots.ablation_bars(ablations, axes, {c: q for c, (q, _) in COMPARISONS.items()})
        fig.tight_layout()
        fig.savefig(DOCS / "ablations.png", dpi=80)
    print("wrote", ", ".join(str(p.relative_to(ROOT)) for p in sorted(DOCS.glob("*.png"))))


if __name__ == "__main__":
    import argparse

    # No options: --help prints what the script writes, instead of writing it.
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    main()
