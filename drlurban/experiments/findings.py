"""What the shipped results say, computed from them: the success table against the paper's
Table I, the selected agent against the last one, how the test episodes ended, and which
variant of each ablation is ahead.

The shipped runs are trained again from time to time, so no finding is typed in prose:
notebooks 08 and 09 print the sentences these functions make from whatever `data/results/`
and `data/ablations/summary.csv` hold, and the prose around them says only what each kind of
sentence means.

Three ways to set a share beside another, from the weakest claim to the strongest:
- *position*: ours is above, below or equal to the other share, as measured (chance alone
  moves it);
- *interval*: our 95 % interval (`statistics.two_level_interval`) includes or excludes the
  other share. The paper publishes one number a cell, from 50 trials of one trained model
  in CARLA, and no interval: an interval of ours that excludes it says our share differs
  from that number, not yet that ours differs from what the paper's method would give in
  our hands, since the paper's number carries its own chance;
- *vs paper* (`statistics.compare_with_published`): the bootstrap of the difference, which
  also resamples the paper's 50 trials; it still cannot count the spread between the
  paper's seeds, which one trained model does not show.
Two shares of ours (two agents, two ablation variants) are set side by side by position and
by whether their intervals overlap. Intervals that do not overlap mean a difference at
least at 95 %, as far as the intervals hold their 95 % (with three seeds that differ much a
two-level interval is a little narrow, and one of [0 %, 0 %] has no width: statistics.py); intervals that overlap do not mean the two are equal, only that these seeds
and episodes do not tell them apart this way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from drlurban.experiments.results_table import PAPER_TRIALS
from drlurban.task.vocabulary import CHECKPOINTS, COLLISION_KINDS, TERMINATIONS

#: two shares closer than this are equal (the shares are means of whole episodes' outcomes)
TIE = 1e-9
SUCCESS_COLUMNS = ("label", "agent", "checkpoint", "share", "low", "high", "seeds", "episodes", "paper", "vs_paper")
FAILURE_COLUMNS = ("run", "episodes", *(f"end: {t}" for t in TERMINATIONS), *(f"collision: {k}" for k in COLLISION_KINDS))
SUMMARY_COLUMNS = ("comparison", "stream", "variant", "paper_setting", "seeds", "episodes",
                   *(c for name in CHECKPOINTS for c in (name, f"{name}_low", f"{name}_high")),
                   *(f"ended_{t}" for t in TERMINATIONS), *COLLISION_KINDS)


def _require(frame: pd.DataFrame, columns, what: str) -> None:
    if not isinstance(frame, pd.DataFrame):
        raise ValueError(f"expected {what} as a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{what} lacks the column(s) {missing}; it needs {list(columns)}")


def percent(share: float, digits: int = 0) -> str:
    """A share as the notebooks print it: 0.587 -> "59 %"."""
    return f"{100 * share:.{digits}f} %"


def _percents(a: float, b: float) -> tuple[str, str]:
    """Two shares, to one decimal where whole percents would print a difference as equal."""
    digits = 1 if f"{100 * a:.0f}" == f"{100 * b:.0f}" and abs(a - b) > TIE else 0
    return percent(a, digits), percent(b, digits)


def position(ours: float, other: float) -> str:
    """"above", "below" or "equal": where `ours` lies against `other`."""
    if abs(ours - other) <= TIE:
        return "equal"
    return "above" if ours > other else "below"


def overlap(low_a: float, high_a: float, low_b: float, high_b: float) -> bool:
    """Whether the intervals [low_a, high_a] and [low_b, high_b] share a point."""
    return max(low_a, low_b) <= min(high_a, high_b) + TIE


def _join(names: list[str]) -> str:
    if not names:
        return "none"
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


# -- the success table against the paper ------------------------------------------------------
def paper_findings(table: pd.DataFrame) -> pd.DataFrame:
    """Per algorithm label, agent and checkpoint of a `results_table.success_table` where the
    paper gives a share: ours, its interval, the paper's share, `position` ("above", "below",
    "equal"), `interval` ("interval includes the paper" or "interval excludes the paper"),
    `verdict` (the two together, e.g. "above, interval excludes the paper") and `vs_paper`
    (the bootstrap test of the difference, which also counts the chance of the paper's
    trials). The empty roundabout, of which the paper gives no table, has no rows."""
    _require(table, SUCCESS_COLUMNS, "a success table (results_table.success_table)")
    rows = []
    for row in table[table["paper"].notna()].itertuples(index=False):
        side = position(row.share, row.paper)
        inside = row.low - TIE <= row.paper <= row.high + TIE
        interval = "interval includes the paper" if inside else "interval excludes the paper"
        rows.append({"label": row.label, "agent": row.agent, "checkpoint": row.checkpoint, "seeds": int(row.seeds),
                     "episodes": int(row.episodes), "share": row.share, "low": row.low, "high": row.high,
                     "paper": row.paper, "position": side, "interval": interval, "verdict": f"{side}, {interval}",
                     "vs_paper": row.vs_paper})
    return pd.DataFrame(rows, columns=["label", "agent", "checkpoint", "seeds", "episodes", "share", "low", "high",
                                       "paper", "position", "interval", "verdict", "vs_paper"])


def paper_sentences(findings: pd.DataFrame) -> list[str]:
    """One line per row of `paper_findings`: ours [interval] against the paper's share, the
    verdict, and what the test that counts the paper's trials says."""
    _require(findings, ("label", "agent", "checkpoint", "share", "low", "high", "paper", "verdict", "vs_paper"),
             "paper findings (paper_findings)")
    return [f"{r.label} {r.agent}, {r.checkpoint}: ours {percent(r.share)} [{percent(r.low)}, {percent(r.high)}], "
            f"paper {percent(r.paper)}: {r.verdict}; counting the paper's {PAPER_TRIALS} trials too: {r.vs_paper}"
            for r in findings.itertuples(index=False)]


def paper_summary(findings: pd.DataFrame) -> list[str]:
    """One sentence per algorithm label and agent of `paper_findings`: the checkpoints where
    ours is above, below or equal to the paper's share, where our interval excludes it, and
    where the test that counts the paper's trials finds ours above or below."""
    _require(findings, ("label", "agent", "checkpoint", "seeds", "episodes", "position", "interval", "vs_paper"),
             "paper findings (paper_findings)")
    lines = []
    for (label, agent), group in findings.groupby(["label", "agent"], sort=False):
        at = {side: list(group.checkpoint[group.position == side]) for side in ("above", "below", "equal")}
        parts = [f"{side} at {_join(at[side])}" for side in ("above", "below", "equal") if at[side]]
        excluded = list(group.checkpoint[group.interval == "interval excludes the paper"])
        test = {side: list(group.checkpoint[group.vs_paper == side]) for side in ("above", "below")}
        lines.append(f"{label} {agent} ({int(group.seeds.iloc[0])} seed(s), {int(group.episodes.iloc[0])} test "
                     f"episodes): against the paper's share, ours is {_join(parts)}. Our interval excludes the "
                     f"paper's share at {_join(excluded)}. Counting the paper's {PAPER_TRIALS} trials too, ours is "
                     f"above at {_join(test['above'])} and below at {_join(test['below'])}.")
    return lines


# -- the selected agent against the last one --------------------------------------------------
def _side_by_side(first: pd.Series, second: pd.Series, names: tuple[str, str]) -> dict:
    """Two rows with share, low and high: which is ahead and whether the intervals overlap."""
    side = position(first["share"], second["share"])
    ahead = {"above": names[0], "below": names[1], "equal": "neither"}[side]
    return {"ahead": ahead, "overlap": overlap(first["low"], first["high"], second["low"], second["high"])}


def agent_findings(table: pd.DataFrame) -> pd.DataFrame:
    """Per algorithm label with both a "selected" and a "last" agent in a
    `results_table.success_table`, and per checkpoint: both shares and intervals, which agent
    is ahead ("selected", "last" or "neither") and whether the intervals overlap. No rows
    where no run saved agents during training (the table then has the last agent alone)."""
    _require(table, SUCCESS_COLUMNS, "a success table (results_table.success_table)")
    rows = []
    for label in dict.fromkeys(table["label"]):
        group = table[table["label"] == label]
        if not {"selected", "last"} <= set(group["agent"]):
            continue
        for name in CHECKPOINTS:
            selected = group[(group.agent == "selected") & (group.checkpoint == name)].iloc[0]
            last = group[(group.agent == "last") & (group.checkpoint == name)].iloc[0]
            rows.append({"label": label, "checkpoint": name,
                         "selected": selected["share"], "selected_low": selected["low"], "selected_high": selected["high"],
                         "last": last["share"], "last_low": last["low"], "last_high": last["high"],
                         **_side_by_side(selected, last, ("selected", "last"))})
    return pd.DataFrame(rows, columns=["label", "checkpoint", "selected", "selected_low", "selected_high", "last",
                                       "last_low", "last_high", "ahead", "overlap"])


def agent_sentences(findings: pd.DataFrame) -> list[str]:
    """One block of lines per algorithm label of `agent_findings`: the goal first, then each
    earlier checkpoint; one line saying so where no run has a selected agent."""
    _require(findings, ("label", "checkpoint", "selected", "selected_low", "selected_high", "last", "last_low",
                        "last_high", "ahead", "overlap"), "agent findings (agent_findings)")
    if findings.empty:
        return ["No run in this table saved agents during training, so every column is the last agent and there is "
                "no selected agent to set beside it."]
    lines = []
    for label, group in findings.groupby("label", sort=False):
        block = [f"{label}: the selected agent against the last one",
                 *_checkpoint_lines(group, ("selected", "selected_low", "selected_high"), ("last", "last_low", "last_high"))]
        lines.append("\n".join(block))
    return lines


WIDTH = max(len(name) for name in CHECKPOINTS)  # the checkpoints' column in the printed findings


def _checkpoint_lines(group: pd.DataFrame, first: tuple[str, str, str], second: tuple[str, str, str]) -> list[str]:
    """A line per checkpoint of `group` (one row each), the goal first: the share [interval] in
    the columns `first` (share, low, high) against those in `second`, which is ahead, and
    whether the intervals overlap."""
    lines = []
    for name in (CHECKPOINTS[-1], *CHECKPOINTS[:-1]):
        r = group[group.checkpoint == name].iloc[0]
        a, b = _percents(r[first[0]], r[second[0]])
        lines.append(f"  {name:<{WIDTH}} {a} [{percent(r[first[1]])}, {percent(r[first[2]])}] against {b} "
                     f"[{percent(r[second[1]])}, {percent(r[second[2]])}]: {_ahead(r.ahead)}, {_overlap(r.overlap)}")
    return lines


def _overlap(overlapping: bool) -> str:
    return "the intervals overlap" if overlapping else "the intervals do not overlap"


def _ahead(name: str) -> str:
    return "neither ahead" if name == "neither" else f"{name} ahead"


# -- how the test episodes ended ----------------------------------------------------------------
def failure_findings(failures: pd.DataFrame) -> pd.DataFrame:
    """Per algorithm label of a `results_table.failure_table` (its runs "SAC s0", "SAC s1",
    ... added up): episodes, endings by cause (`TERMINATIONS`), collisions by kind
    (`COLLISION_KINDS`), `failures` (the episodes that did not end at the goal) and the
    shares the paper's failure analysis speaks of: `collision_of_failures` and
    `rear_end_of_failures` (of the failed episodes), `rear_end_of_collisions` (NaN where a
    denominator is 0)."""
    _require(failures, FAILURE_COLUMNS, "a failure table (results_table.failure_table)")
    counts = [c for c in failures.columns if c != "run"]
    labels = failures["run"].str.rsplit(" ", n=1).str[0]  # "SAC 40k s0" -> "SAC 40k"
    if failures.empty:
        return pd.DataFrame(columns=["label", *counts, "failures", "collision_of_failures", "rear_end_of_failures",
                                     "rear_end_of_collisions"])
    summed = failures[counts].groupby(labels, sort=False).sum().reset_index(names="label")
    summed["failures"] = summed["episodes"] - summed["end: goal"]
    with np.errstate(invalid="ignore", divide="ignore"):
        fails = summed["failures"].where(summed["failures"] > 0)
        collisions = summed["end: collision"].where(summed["end: collision"] > 0)
        summed["collision_of_failures"] = summed["end: collision"] / fails
        summed["rear_end_of_failures"] = summed["collision: rear_end"] / fails
        summed["rear_end_of_collisions"] = summed["collision: rear_end"] / collisions
    return summed


def failure_sentences(findings: pd.DataFrame) -> list[str]:
    """One line per algorithm label of `failure_findings`: how its episodes ended, how its
    collisions happened, and the share of its failed episodes that were rear-end collisions."""
    _require(findings, ("label", *FAILURE_COLUMNS[1:], "failures"), "failure findings (failure_findings)")
    lines = []
    for r in findings.to_dict("records"):
        others = [f"{r['end: ' + t]} {WORDS.get(t, t)}" for t in TERMINATIONS if t not in ("goal", "collision")]
        if r.get("end: other"):  # a cause outside TERMINATIONS (failure_table's "end: other")
            others.append(f"{int(r['end: other'])} by another cause")
        line = (f"{r['label']}: {r['episodes']} test episodes, {r['end: goal']} at the goal; of the {r['failures']} "
                f"that failed, {r['end: collision']} ended in a collision, " + ", ".join(others) + ".")
        if r["end: collision"]:
            kinds = ", ".join(f"{r['collision: ' + k]} {WORDS.get(k, k)}" for k in COLLISION_KINDS)
            line += (f" The collisions: {kinds}; rear-end collisions are {percent(r['rear_end_of_collisions'])} of "
                     f"them and {percent(r['rear_end_of_failures'])} of the failed episodes.")
        lines.append(line)
    return lines


#: how the sentences name the termination causes and collision kinds
WORDS = {"off_route": "off route", "off_road": "off road", "time_limit": "at the time limit",
         "rear_end": "rear-end", "hit_from_behind": "hit from behind", "side": "side"}


# -- the ablations -----------------------------------------------------------------------------
def read_ablation_summary(path: Path) -> pd.DataFrame:
    """`data/ablations/summary.csv` (written by `python -m drlurban ablation-table`) as a data
    frame, one row per comparison, stream and variant."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no ablation summary at {str(path)!r}; `python -m drlurban ablation-table` writes "
                         "data/ablations/summary.csv")
    summary = pd.read_csv(path)
    _require(summary, SUMMARY_COLUMNS, f"the ablation summary {str(path)!r}")
    summary["paper_setting"] = summary["paper_setting"].astype(str).str.lower() == "true"
    return summary


def ablation_findings(summary: pd.DataFrame) -> pd.DataFrame:
    """Per comparison and stream of an ablation summary (`read_ablation_summary`), each variant
    against the paper's setting (or, where that one has no finished runs on the stream, the
    first variant listed), at every checkpoint: both shares and intervals, which variant is
    ahead (its name, or "neither") and whether the intervals overlap; with each side's
    collisions and rear-end collisions."""
    _require(summary, SUMMARY_COLUMNS, "an ablation summary (read_ablation_summary)")
    rows = []
    for (comparison, stream), group in summary.groupby(["comparison", "stream"], sort=False):
        papers = group[group["paper_setting"].astype(bool)]
        reference = (papers if len(papers) else group).iloc[0]
        for _, variant in group[group["variant"] != reference["variant"]].iterrows():
            for name in CHECKPOINTS:
                a = pd.Series({"share": variant[name], "low": variant[f"{name}_low"], "high": variant[f"{name}_high"]})
                b = pd.Series({"share": reference[name], "low": reference[f"{name}_low"],
                               "high": reference[f"{name}_high"]})
                rows.append({"comparison": comparison, "stream": stream, "variant": variant["variant"],
                             "reference": reference["variant"], "reference_is_paper": bool(reference["paper_setting"]),
                             "checkpoint": name, "share": a.share, "low": a.low, "high": a.high,
                             "reference_share": b.share, "reference_low": b.low, "reference_high": b.high,
                             **_side_by_side(a, b, (variant["variant"], reference["variant"])),
                             "collisions": int(variant["ended_collision"]), "rear_end": int(variant["rear_end"]),
                             "reference_collisions": int(reference["ended_collision"]),
                             "reference_rear_end": int(reference["rear_end"]), "episodes": int(variant["episodes"]),
                             "reference_episodes": int(reference["episodes"])})
    return pd.DataFrame(rows, columns=["comparison", "stream", "variant", "reference", "reference_is_paper",
                                       "checkpoint", "share", "low", "high", "reference_share", "reference_low",
                                       "reference_high", "ahead", "overlap", "collisions", "rear_end",
                                       "reference_collisions", "reference_rear_end", "episodes",
                                       "reference_episodes"])


def ablation_sentences(findings: pd.DataFrame) -> list[str]:
    """One block of lines per comparison, stream and variant of `ablation_findings`: the
    stream, then a line per checkpoint, the goal first (both shares, which is ahead, whether
    the intervals overlap), and the collisions (rear-end among them) of both."""
    _require(findings, ("comparison", "stream", "variant", "reference", "reference_is_paper", "checkpoint", "share",
                        "low", "high", "reference_share", "reference_low", "reference_high", "ahead", "overlap",
                        "collisions", "rear_end", "reference_collisions", "reference_rear_end", "episodes",
                        "reference_episodes"), "ablation findings (ablation_findings)")
    lines = []
    for (comparison, stream, variant), group in findings.groupby(["comparison", "stream", "variant"], sort=False):
        first = group.iloc[0]
        reference = first.reference + (" (the paper's setting)" if first.reference_is_paper else "")
        block = [f"{comparison}, {stream} stream: {variant} against {reference}",
                 *_checkpoint_lines(group, ("share", "low", "high"), ("reference_share", "reference_low", "reference_high"))]
        block.append(f"  {'collisions':<{WIDTH}} {first.collisions} of {first.episodes} episodes ({first.rear_end} "
                     f"rear-end) against {first.reference_collisions} of {first.reference_episodes} "
                     f"({first.reference_rear_end} rear-end)")
        lines.append("\n".join(block))
    return lines


#: What the motion variants of the `perception` study aim at, against the paper's state on the
#: same validation episodes: the rear-end and side collisions together at most this share of
#: the paper's state's ("collision_ratio", per episode), and the goal reached in at least this
#: share of the episodes ("goal"). Set before the study's runs, like the VAE's goals
#: (drlurban.vae.metrics.GOALS).
MOTION_GOALS = {"collision_ratio": 0.5, "goal": 0.75}
MOTION_COLUMNS = ("variant", "reference", "is_reference", "seeds", "episodes", "goal", "goal_low", "goal_high",
                  "goal_met", "collisions", "rate", "reference_collisions", "reference_episodes", "reference_rate",
                  "ratio", "collisions_met")


def motion_goal_findings(summary: pd.DataFrame, comparison: str = "perception") -> pd.DataFrame:
    """Each variant of `comparison` on the validation stream of an ablation summary
    (`read_ablation_summary`) against MOTION_GOALS, the paper's setting its reference: the goal
    share [interval] and whether it reaches MOTION_GOALS["goal"] (as measured); the rear-end and
    side collisions together, per episode, their ratio to the reference's (NaN where the
    reference has none) and whether it is at most MOTION_GOALS["collision_ratio"]. The
    reference's own row has the goal only. No rows while the comparison has no finished run
    of its paper setting on the validation stream."""
    _require(summary, SUMMARY_COLUMNS, "an ablation summary (read_ablation_summary)")
    rows = summary[(summary["comparison"] == comparison) & (summary["stream"] == "validation")]
    papers = rows[rows["paper_setting"].astype(bool)]
    out = []
    if len(papers):
        ref = papers.iloc[0]
        ref_collisions = int(ref["rear_end"]) + int(ref["side"])
        ref_rate = ref_collisions / int(ref["episodes"])
        for _, r in rows.iterrows():
            is_ref = r["variant"] == ref["variant"]
            collisions = int(r["rear_end"]) + int(r["side"])
            rate = collisions / int(r["episodes"])
            ratio = rate / ref_rate if ref_rate > 0 else float("nan")
            out.append({"variant": r["variant"], "reference": ref["variant"], "is_reference": bool(is_ref),
                        "seeds": int(r["seeds"]), "episodes": int(r["episodes"]), "goal": r["goal"],
                        "goal_low": r["goal_low"], "goal_high": r["goal_high"],
                        "goal_met": bool(r["goal"] >= MOTION_GOALS["goal"] - TIE), "collisions": collisions,
                        "rate": rate, "reference_collisions": ref_collisions,
                        "reference_episodes": int(ref["episodes"]), "reference_rate": ref_rate,
                        "ratio": float("nan") if is_ref else ratio,
                        "collisions_met": None if is_ref or ref_rate == 0 else bool(ratio <= MOTION_GOALS["collision_ratio"] + TIE)})
    return pd.DataFrame(out, columns=list(MOTION_COLUMNS))


def motion_goal_sentences(findings: pd.DataFrame) -> list[str]:
    """One line per row of `motion_goal_findings`: the goal share against its aim, and for a
    motion variant its rear-end and side collisions against the paper's state's."""
    _require(findings, MOTION_COLUMNS, "motion goal findings (motion_goal_findings)")
    if findings.empty:
        return ["No finished runs of the paper's state on the validation stream yet: nothing to set the goals against."]
    aim, ratio_aim = MOTION_GOALS["goal"], MOTION_GOALS["collision_ratio"]
    lines = []
    for r in findings.itertuples(index=False):
        name = f"{r.variant} (the paper's state)" if r.is_reference else r.variant
        goal = "at or above" if r.goal_met else "below"
        collisions = f"rear-end and side collisions in {r.collisions} of {r.episodes} episodes ({r.rate:.3f} an episode)"
        head = (f"{name}, {r.seeds} seed(s): goal {percent(r.goal)} [{percent(r.goal_low)}, {percent(r.goal_high)}], "
                f"{goal} the aim of {percent(aim)}; {collisions}")
        if r.is_reference:
            lines.append(head + ".")
        elif r.collisions_met is None:
            lines.append(head + ", where the paper's state had none: no ratio to set against the aim.")
        else:
            within = "within" if r.collisions_met else "above"
            lines.append(head + f" against {r.reference_collisions} of {r.reference_episodes} "
                         f"({r.reference_rate:.3f}): {r.ratio:.2f} times the paper's state's, {within} the aim of "
                         f"at most {ratio_aim:g} times.")
    return lines


#: What the retrained table aims at, set before its test episodes are read: each algorithm of
#: the paper's Table I (PAPER_ALGORITHMS) at or above the paper's share at every checkpoint on
#: dense traffic, as measured; DDQN reaching the goal on the empty roundabout in every seed; SAC
#: reaching the goal in at least PLAN_GOALS["sac_goal"] of its dense test episodes. Each is read
#: on the published agent (the one selected on validation episodes, else the last).
PLAN_GOALS = {"sac_goal": 0.75}
PAPER_ALGORITHMS = ("DDQN", "TD3", "SAC")
PLAN_GOAL_COLUMNS = ("goal", "label", "agent", "met", "detail")


def _published_agent(rows: pd.DataFrame) -> str:
    return "selected" if (rows["agent"] == "selected").any() else "last"


def plan_goal_findings(dense: pd.DataFrame, empty_failures: pd.DataFrame) -> pd.DataFrame:
    """The retrained table against PLAN_GOALS: one row per aim and algorithm, `met` True or False
    (None where there are no runs to judge it on) and `detail`, the figures behind it. `dense`:
    the dense `results_table.success_table`; `empty_failures`: the empty roundabout's
    `results_table.failure_table` (a row per run: "DDQN s0", ...)."""
    _require(dense, SUCCESS_COLUMNS, "a success table (results_table.success_table)")
    _require(empty_failures, FAILURE_COLUMNS, "a failure table (results_table.failure_table)")
    rows = []
    for label in PAPER_ALGORITHMS:
        ours = dense[dense["label"] == label]
        if ours.empty:
            rows.append({"goal": "at or above the paper at every checkpoint", "label": label, "agent": None,
                         "met": None, "detail": "no runs on dense traffic"})
            continue
        agent = _published_agent(ours)
        cells = ours[(ours["agent"] == agent) & ours["paper"].notna()]
        below = [f"{r.checkpoint} ({percent(r.share)} against {percent(r.paper)})"
                 for r in cells.itertuples(index=False) if r.share < r.paper - TIE]
        rows.append({"goal": "at or above the paper at every checkpoint", "label": label, "agent": agent,
                     "met": not below, "detail": f"below at {_join(below)}" if below else
                     f"at or above at all {len(cells)} checkpoints"})
    ddqn = empty_failures[empty_failures["run"].str.rsplit(" ", n=1).str[0] == "DDQN"]
    if ddqn.empty:
        rows.append({"goal": "the goal of the empty roundabout in every seed", "label": "DDQN", "agent": None,
                     "met": None, "detail": "no runs on the empty roundabout"})
    else:
        seeds = [f"{r['run'].rsplit(' ', 1)[1]} {r['end: goal']} of {r['episodes']}" for r in ddqn.to_dict("records")]
        rows.append({"goal": "the goal of the empty roundabout in every seed", "label": "DDQN", "agent": "published",
                     "met": bool((ddqn["end: goal"] > 0).all()), "detail": "test episodes at the goal: " + ", ".join(seeds)})
    sac = dense[(dense["label"] == "SAC") & (dense["checkpoint"] == "goal")]
    aim = PLAN_GOALS["sac_goal"]
    if sac.empty:
        rows.append({"goal": f"a goal share of at least {percent(aim)}", "label": "SAC", "agent": None, "met": None,
                     "detail": "no runs on dense traffic"})
    else:
        r = sac[sac["agent"] == _published_agent(sac)].iloc[0]
        rows.append({"goal": f"a goal share of at least {percent(aim)}", "label": "SAC", "agent": r["agent"],
                     "met": bool(r["share"] >= aim - TIE),
                     "detail": f"{percent(r['share'])} [{percent(r['low'])}, {percent(r['high'])}] on dense traffic"})
    return pd.DataFrame(rows, columns=list(PLAN_GOAL_COLUMNS))


def plan_goal_sentences(findings: pd.DataFrame) -> list[str]:
    """One line per row of `plan_goal_findings`: the aim, whether it is met, and its figures."""
    _require(findings, PLAN_GOAL_COLUMNS, "plan goal findings (plan_goal_findings)")
    def verdict(met) -> str:
        return "not judged" if met is None or pd.isna(met) else "met" if met else "not met"

    return [f"{r.label}, {r.goal}: {verdict(r.met)}"
            f"{'' if r.agent is None or pd.isna(r.agent) or r.agent == 'published' else f' ({r.agent} agent)'}; {r.detail}."
            for r in findings.itertuples(index=False)]


def stream_sentences(summary: pd.DataFrame) -> list[str]:
    """Which comparisons of an ablation summary were scored on which stream: one line for the
    validation stream, the one choices are made on, and one for the test stream, whose runs
    were scored before the validation stream existed and are to be trained again."""
    _require(summary, ("comparison", "stream"), "an ablation summary (read_ablation_summary)")
    unknown = sorted(set(summary["stream"]) - {"validation", "test"})
    if unknown:
        raise ValueError(f"unknown stream(s) {unknown} in the ablation summary; accepted: 'validation', 'test'")
    on = {s: list(dict.fromkeys(summary.comparison[summary.stream == s])) for s in ("validation", "test")}
    lines = [f"Scored on the validation stream (where choices are made): {_join(on['validation'])}."]
    if on["test"]:
        lines.append(f"Scored on the test stream, before the validation stream existed: {_join(on['test'])}. These "
                     "are to be trained again and scored on the validation stream; no choice is made on them.")
    else:
        lines.append("Scored on the test stream: none.")
    return lines
