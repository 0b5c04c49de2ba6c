"""How many decisions each row of the plan trains: 200 000, or longer where its curve still rises.

The paper trained its agents for 140 to 200 "epochs" of a size it does not give, so the budget
is ours to choose. The plan's runs train 200 000 decisions (`BASE_STEPS`), except on dense
traffic where the row's learning curve still rose at 200 000: those train `LONGER_STEPS`. The
rule (`RULE`), applied to the runs named in `EVIDENCE`:

- a row's evidence is its runs of 200 000 decisions on dense traffic with the plan's VAE: the
  studies' runs of `data/ablations/` with the settings the row trains where its study has
  chosen them (the motion row: the perception study's speed-stretched boxes), else with any of
  the row's candidate settings (SAC: either temperature; DDQN: the `ddqn_dense` variants), or,
  for a row with none there when the budgets were decided (TD3), the runs of `data/results/`
  shipped then, on the CPU-budget VAE;
- from each run's learning curve (`progress.csv`: the evaluations during training, one every
  5 000 decisions, on the run's own training stream, so that no validation or test episode is
  read), the goal share of its evaluations after 100 000 and up to 150 000 decisions and of
  those after 150 000 and up to 200 000;
- the rise is the mean over the runs of the second window's mean minus the first's, with the
  two-level interval of `statistics.rise_interval` (runs, then evaluations within each);
- the curve still rises where the whole 95 % interval is above 0; then the row's dense runs
  train 1.5 times as long. The selection scores, on validation episodes, every agent saved
  from half the budget on (`jobs.select_agent`), the one at 200 000 among them, so a budget
  longer than a row needs costs time rather than the shorter budget's agent; 1.5 times, not more, because the rise was measured over 50 000
  decisions, and every 100 000 more cost each of the row's seeds half a run again.

The rule was written after a first look at these curves (their goal shares by window), which
hold no validation or test episode; its test is the one the success table uses against the
paper (an interval that excludes 0). `python scripts/budget_table.py` writes the evidence and
the verdicts into the README, from what the rule read of the runs (`EVIDENCE_FILE`, which
`--extract` writes from the runs themselves).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from drlurban.experiments import statistics

ROOT = Path(__file__).resolve().parents[2]
BASE_STEPS = 200_000
LONGER_STEPS = 300_000  # 1.5 x BASE_STEPS
WINDOWS = ((100_000, 150_000), (150_000, 200_000))  # (after, up to and including), decisions
RULE = ("a row's dense runs train 300 000 decisions instead of 200 000 where the goal share of its runs' "
        "evaluations during training rose from 100k-150k to 150k-200k decisions with the whole 95 % "
        "two-level interval (runs, then evaluations) above 0")

#: What the rule read of them (`extract_evidence`), relative to the repository's root.
EVIDENCE_FILE = "data/budgets/evidence.csv"

#: The runs each row's verdict was read from (relative to the repository's root).
EVIDENCE = {
    "sac": ("data/ablations/sac-dense-vae_paper-s0", "data/ablations/sac-dense-vae_paper-s1",
            "data/ablations/sac-dense-vae_paper-s2", "data/ablations/sac-dense-vae_paper_alpha-s0"),
    "td3": ("data/results/td3-dense-s0", "data/results/td3-dense-s1", "data/results/td3-dense-s2"),
    "ddqn": ("data/ablations/ddqn-dense-vae_paper-s0", "data/ablations/ddqn-dense-vae_paper-s1",
             "data/ablations/ddqn-dense-vae_paper-s2", "data/ablations/ddqn-dense-vae_paper_kappa02-s0"),
    # the perception study's choice, the state the row trains: speed-stretched boxes
    "sac-motion": ("data/ablations/sac-dense-vae_paper_velocity-s0", "data/ablations/sac-dense-vae_paper_velocity-s1",
                   "data/ablations/sac-dense-vae_paper_velocity-s2"),
}

#: The decision: the dense-traffic budget of each row (`RULE` on `EVIDENCE`; a test recomputes it).
DENSE_STEPS = {"sac": BASE_STEPS, "td3": LONGER_STEPS, "ddqn": BASE_STEPS, "sac-motion": LONGER_STEPS}


def steps(row: str, scenario: str) -> int:
    """The plan's decisions for a run of `row` (a key of reproduce.ROWS) on `scenario`."""
    if scenario == "dense":
        if row not in DENSE_STEPS:
            raise ValueError(f"no dense-traffic budget for row {row!r}; the rows with one: {sorted(DENSE_STEPS)}")
        return DENSE_STEPS[row]
    return BASE_STEPS


@dataclass(frozen=True)
class Rise:
    """A row's evidence read by the rule: each run's goal share in the two windows, the rise
    (mean over runs of the later minus the earlier) and its 95 % interval."""
    runs: tuple[str, ...]
    before: tuple[float, ...]
    after: tuple[float, ...]
    rise: float
    low: float
    high: float

    @property
    def rising(self) -> bool:
        return self.low > 0


def window_goal_shares(progress: pd.DataFrame) -> tuple:
    """The goal shares of a learning curve's evaluations in each of WINDOWS."""
    decision, goal = progress["step"], progress["reach_goal"]
    return tuple(goal[(decision > lo) & (decision <= hi)].dropna().to_numpy() for lo, hi in WINDOWS)


def extract_evidence(root: Path = ROOT) -> pd.DataFrame:
    """What the rule reads of EVIDENCE's runs, one row an evaluation inside WINDOWS: the plan's
    row, the run, the decision and the goal share. Kept in EVIDENCE_FILE, so that the verdicts
    can be read again after a run read here is replaced (the shipped TD3 runs, once the
    retrained table replaces data/results)."""
    rows = []
    for row, runs in EVIDENCE.items():
        for run in runs:
            progress = pd.read_csv(Path(root) / run / "progress.csv")
            if progress["step"].max() != BASE_STEPS:
                raise ValueError(f"{run} trained {progress['step'].max():,} decisions; the rule reads runs of "
                                 f"{BASE_STEPS:,} (its windows: {WINDOWS})")
            inside = progress[(progress["step"] > WINDOWS[0][0]) & (progress["step"] <= WINDOWS[-1][1])]
            rows += [{"row": row, "run": run, "step": int(step), "reach_goal": float(goal)}
                     for step, goal in zip(inside["step"], inside["reach_goal"]) if pd.notna(goal)]
    return pd.DataFrame(rows, columns=["row", "run", "step", "reach_goal"])


def read_evidence(path: Path | None = None) -> pd.DataFrame:
    """EVIDENCE_FILE (or `path`) as `extract_evidence` wrote it."""
    return pd.read_csv(path or ROOT / EVIDENCE_FILE)


def late_rise(evidence: pd.DataFrame, row: str) -> Rise:
    """The rule's reading of `row`'s runs in `evidence` (`extract_evidence`'s table)."""
    mine = evidence[evidence["row"] == row]
    if mine.empty:
        raise ValueError(f"no evidence for row {row!r}; the rows with some: {sorted(evidence['row'].unique())}")
    runs = tuple(dict.fromkeys(mine["run"]))
    before, after = [], []
    for run in runs:
        early, late = window_goal_shares(mine[mine["run"] == run])
        before.append(early)
        after.append(late)
    rise, low, high = statistics.rise_interval(before, after)
    return Rise(runs, tuple(float(b.mean()) for b in before), tuple(float(a.mean()) for a in after),
                rise, low, high)


def rule_steps(rise: Rise) -> int:
    """The dense budget the rule gives a row whose evidence reads `rise`."""
    return LONGER_STEPS if rise.rising else BASE_STEPS


def markdown(rises: dict[str, Rise]) -> str:
    """The evidence and the verdicts (`late_rise` of each row), one row of the plan a line."""
    lines = ["| row | runs read | goal share, 100k-150k -> 150k-200k decisions, each run | rise, points "
             "[95 % interval] | dense budget |", "|---|---|---|---|---|"]
    for row, rise in rises.items():
        shares = ", ".join(f"{b:.0%} -> {a:.0%}" for b, a in zip(rise.before, rise.after))
        names = ", ".join(f"`{Path(r).parent.name}/{Path(r).name}`" for r in rise.runs)
        lines.append(f"| {row} | {names} | {shares} | {100 * rise.rise:+.1f} [{100 * rise.low:+.1f}, {100 * rise.high:+.1f}] | "
                     f"{DENSE_STEPS[row]:,} |")
    return "\n".join(lines)
