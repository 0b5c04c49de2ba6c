"""The findings notebooks 08 and 09 print: computed from the tables, on hand-made tables with
known answers and on the shipped results."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drlurban.experiments import findings as F
from drlurban.experiments.results_table import failure_table, load_runs, success_table
from drlurban.task.vocabulary import CHECKPOINTS, COLLISION_KINDS, TERMINATIONS

ROOT = Path(__file__).resolve().parent.parent


def cell(label="SAC", agent="last", checkpoint="goal", share=0.5, low=0.4, high=0.6, paper=0.5,
         vs_paper="not distinguishable"):
    return {"algo": label.split()[0], "label": label, "agent": agent, "decisions": 200_000, "checkpoint": checkpoint,
            "share": share, "low": low, "high": high, "seeds": 3, "episodes": 150, "paper": paper,
            "vs_paper": vs_paper, "difference_low": np.nan, "difference_high": np.nan}


def test_position_interval_and_verdict_of_each_cell():
    table = pd.DataFrame([
        cell(checkpoint="entrance", share=0.95, low=0.91, high=0.99, paper=0.86),  # above, outside
        cell(checkpoint="first_exit", share=0.85, low=0.78, high=0.91, paper=0.80),  # above, inside
        cell(checkpoint="second_exit", share=0.35, low=0.28, high=0.43, paper=0.52, vs_paper="below"),
        cell(checkpoint="desired_exit", share=0.59, low=0.51, high=0.68, paper=0.64),  # below, inside
        cell(checkpoint="goal", share=0.58, low=0.50, high=0.66, paper=0.58),  # equal
    ])
    found = F.paper_findings(table)
    assert list(found.verdict) == ["above, interval excludes the paper", "above, interval includes the paper",
                                   "below, interval excludes the paper", "below, interval includes the paper",
                                   "equal, interval includes the paper"]
    assert list(found.vs_paper) == list(table.vs_paper)
    (summary,) = F.paper_summary(found)
    assert "ours is above at entrance and first_exit, below at second_exit and desired_exit and equal at goal" in summary
    assert "Our interval excludes the paper's share at entrance and second_exit." in summary
    assert "ours is above at none and below at second_exit." in summary
    lines = F.paper_sentences(found)
    assert lines[0] == ("SAC last, entrance: ours 95 % [91 %, 99 %], paper 86 %: above, interval excludes the paper; "
                        "counting the paper's 50 trials too: not distinguishable")


def test_a_paper_share_on_an_interval_bound_is_included_and_the_empty_roundabout_has_no_findings():
    table = pd.DataFrame([cell(low=0.5, high=0.7, share=0.6, paper=0.5), cell(label="TD3", paper=np.nan)])
    found = F.paper_findings(table)
    assert list(found.label) == ["SAC"] and found.interval.iloc[0] == "interval includes the paper"


def test_the_selected_agent_against_the_last_one():
    rows = []
    for k, name in enumerate(CHECKPOINTS):
        rows.append(cell(agent="selected", checkpoint=name, share=0.6, low=0.5, high=0.7))
        rows.append(cell(agent="last", checkpoint=name, share=[0.2, 0.6, 0.65, 0.4, 0.7][k],
                         low=[0.1, 0.5, 0.55, 0.3, 0.6][k], high=[0.3, 0.7, 0.75, 0.49, 0.8][k]))
    found = F.agent_findings(pd.DataFrame(rows))
    assert list(found.ahead) == ["selected", "neither", "last", "selected", "last"]
    assert list(found.overlap) == [False, True, True, False, True]
    (block,) = F.agent_sentences(found)
    lines = block.splitlines()
    assert lines[0] == "SAC: the selected agent against the last one" and lines[1].split()[0] == "goal"
    assert lines[1].endswith("last ahead, the intervals overlap")
    assert lines[2].split()[0] == "entrance" and lines[2].endswith("selected ahead, the intervals do not overlap")


def test_without_a_selected_agent_one_line_says_so():
    table = pd.DataFrame([cell(checkpoint=name) for name in CHECKPOINTS])
    found = F.agent_findings(table)
    assert found.empty
    assert F.agent_sentences(found) == ["No run in this table saved agents during training, so every column is the "
                                        "last agent and there is no selected agent to set beside it."]


def failure_row(run, goal, collision, off_road, rear_end, side):
    row = {"run": run, "episodes": goal + collision + off_road}
    row.update({f"end: {t}": 0 for t in TERMINATIONS})
    row.update({"end: goal": goal, "end: collision": collision, "end: off_road": off_road})
    row.update({f"collision: {k}": 0 for k in COLLISION_KINDS})
    row.update({"collision: rear_end": rear_end, "collision: side": side})
    return row


def test_failures_are_added_up_per_algorithm_and_budget():
    failures = pd.DataFrame([failure_row("SAC 40k s0", 10, 30, 10, 20, 10), failure_row("SAC 40k s1", 20, 20, 10, 5, 15),
                             failure_row("TD3 s0", 50, 0, 0, 0, 0)])
    found = F.failure_findings(failures).set_index("label")
    assert list(found.index) == ["SAC 40k", "TD3"]
    sac = found.loc["SAC 40k"]
    assert (sac["episodes"], sac["failures"], sac["end: collision"], sac["collision: rear_end"]) == (100, 70, 50, 25)
    assert sac["collision_of_failures"] == pytest.approx(50 / 70) and sac["rear_end_of_collisions"] == 0.5
    assert np.isnan(found.loc["TD3", "rear_end_of_failures"])  # no failure: no share
    sac_line, td3_line = F.failure_sentences(found.reset_index())
    assert sac_line.startswith("SAC 40k: 100 test episodes, 30 at the goal; of the 70 that failed, 50 ended in a "
                               "collision, 0 off route, 20 off road, 0 at the time limit.")
    assert "25 rear-end, 0 hit from behind, 25 side; rear-end collisions are 50 % of them and 36 % of the failed" in sac_line
    assert "collisions:" not in td3_line.lower()
    odd = failures.assign(**{"end: other": [0, 3, 0]})
    odd.loc[1, "episodes"] += 3
    assert "20 off road, 0 at the time limit, 3 by another cause." in F.failure_sentences(F.failure_findings(odd))[0]


def summary_row(comparison, stream, variant, paper, goal, goal_low, goal_high, collisions=10, rear_end=5):
    row = {"comparison": comparison, "stream": stream, "variant": variant, "paper_setting": paper, "seeds": 3,
           "episodes": 150}
    for name in CHECKPOINTS:
        row.update({name: 0.5, f"{name}_low": 0.4, f"{name}_high": 0.6})
    row.update({"goal": goal, "goal_low": goal_low, "goal_high": goal_high})
    row.update({f"ended_{t}": 0 for t in TERMINATIONS})
    row.update({"ended_collision": collisions, **{k: 0 for k in COLLISION_KINDS}, "rear_end": rear_end})
    return row


def test_each_variant_is_set_beside_the_papers_setting_on_its_own_stream():
    summary = pd.DataFrame([
        summary_row("shape", "validation", "sac-base", True, 0.0, 0.0, 0.0),
        summary_row("shape", "validation", "sac-linear", False, 0.13, 0.0, 0.23),
        summary_row("shape", "validation", "sac-quadratic", False, 0.10, 0.04, 0.17, collisions=20, rear_end=12),
        summary_row("shape", "test", "sac-linear", False, 0.2, 0.1, 0.3),  # no paper row on this stream
        summary_row("shape", "test", "sac-quadratic", False, 0.2, 0.1, 0.3),
    ])
    found = F.ablation_findings(summary)
    goal = found[found.checkpoint == "goal"].set_index(["stream", "variant"])
    assert goal.loc[("validation", "sac-linear"), "ahead"] == "sac-linear"
    assert bool(goal.loc[("validation", "sac-linear"), "overlap"])  # [0, 0.23] meets [0, 0]
    assert not goal.loc[("validation", "sac-quadratic"), "overlap"]  # [0.04, 0.17] does not
    assert goal.loc[("test", "sac-quadratic"), "reference"] == "sac-linear"
    assert goal.loc[("test", "sac-quadratic"), "ahead"] == "neither"
    assert set(found[found.checkpoint == "entrance"].ahead) == {"neither"}
    blocks = F.ablation_sentences(found)
    assert len(blocks) == 3
    lines = blocks[1].splitlines()
    assert lines[0] == "shape, validation stream: sac-quadratic against sac-base (the paper's setting)"
    assert lines[1].split() == ["goal", "10", "%", "[4", "%,", "17", "%]", "against", "0", "%", "[0", "%,", "0", "%]:",
                                "sac-quadratic", "ahead,", "the", "intervals", "do", "not", "overlap"]
    assert lines[-1].split()[1:] == "20 of 150 episodes (12 rear-end) against 10 of 150 (5 rear-end)".split()
    assert blocks[2].splitlines()[0] == "shape, test stream: sac-quadratic against sac-linear"
    assert F.stream_sentences(summary) == [
        "Scored on the validation stream (where choices are made): shape.",
        "Scored on the test stream, before the validation stream existed: shape. These are to be trained again and "
        "scored on the validation stream; no choice is made on them."]


def test_shares_that_round_alike_print_with_a_decimal():
    assert F._percents(0.0267, 0.0333) == ("2.7 %", "3.3 %")
    assert F._percents(0.85, 0.85) == ("85 %", "85 %")
    assert F._percents(0.42, 0.53) == ("42 %", "53 %")


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match=r"lacks the column\(s\) \['vs_paper'\]; it needs"):
        F.paper_findings(pd.DataFrame([cell()]).drop(columns="vs_paper"))
    with pytest.raises(ValueError, match="as a pandas DataFrame, got list"):
        F.failure_findings([])
    with pytest.raises(ValueError, match="no ablation summary at 'nowhere.csv'"):
        F.read_ablation_summary(Path("nowhere.csv"))
    with pytest.raises(ValueError, match=r"unknown stream\(s\) \['training'\].*accepted: 'validation', 'test'"):
        F.stream_sentences(pd.DataFrame({"comparison": ["shape"], "stream": ["training"]}))


def test_the_shipped_results_give_a_finding_for_every_cell():
    runs = load_runs(ROOT / "data" / "results")
    table = success_table(runs, "dense")
    found = F.paper_findings(table)
    assert len(found) == len(table[table.paper.notna()]) and found.verdict.notna().all()
    inside = (found.low <= found.paper) & (found.paper <= found.high)
    assert (found.interval == np.where(inside, "interval includes the paper", "interval excludes the paper")).all()
    failures = F.failure_findings(failure_table(runs, "dense"))
    assert (failures.failures == failures[[f"end: {t}" for t in TERMINATIONS if t != "goal"]].sum(axis=1)).all()


def test_the_shipped_ablation_summary_gives_a_block_per_variant():
    summary = F.read_ablation_summary(ROOT / "data" / "ablations" / "summary.csv")
    blocks = F.ablation_sentences(F.ablation_findings(summary))
    assert len(blocks) == int((~summary.paper_setting).sum())
    assert all(len(b.splitlines()) == len(CHECKPOINTS) + 2 for b in blocks)


def test_the_three_intervals_of_every_cell():
    from drlurban.experiments.results_table import interval_comparison
    from drlurban.experiments.statistics import seed_level_interval, two_level_interval, wilson

    runs = load_runs(ROOT / "data" / "results")
    intervals = interval_comparison(runs, "dense")
    table = success_table(runs, "dense")
    assert len(intervals) == len(table)
    assert np.allclose(intervals.two_level_low, table.low) and np.allclose(intervals.two_level_high, table.high)
    sac = [r for r in runs if r["summary"]["job"]["algo"] == "sac" and r["summary"]["job"]["scenario"] == "dense"]
    reached = [r["checkpoints"] >= 5 for r in sac]
    row = intervals[(intervals.label == "SAC") & (intervals.checkpoint == "goal")].iloc[0]
    assert (row.seed_low, row.seed_high) == seed_level_interval(reached)[1:]
    assert (row.two_level_low, row.two_level_high) == two_level_interval(reached)[1:]
    assert (row.pooled_low, row.pooled_high) == wilson(sum(int(r.sum()) for r in reached), 150)
    assert row.wider == (row.two_level_high - row.two_level_low >= row.seed_high - row.seed_low)
    with pytest.raises(ValueError, match=r"unknown scenario 'busy'; accepted: \["):
        interval_comparison(runs, "busy")


def test_the_motion_variants_are_set_against_their_goals_and_the_papers_state():
    def row(variant, paper, goal, rear_end, side, episodes=150):
        r = summary_row("perception", "validation", variant, paper, goal, goal - 0.1, goal + 0.1, rear_end=rear_end)
        return {**r, "side": side, "episodes": episodes}
    summary = pd.DataFrame([
        row("sac-paper", True, 0.56, 30, 10),                 # 40 of 150
        row("sac-motion", False, 0.75, 12, 8),                # 20 of 150: half, the goal reached
        row("sac-velocity", False, 0.74, 15, 6, episodes=100),  # 21 of 100: 0.21 against 0.267, above half
        summary_row("perception", "test", "sac-motion", False, 0.9, 0.8, 1.0, rear_end=0),  # another stream
        summary_row("shape", "validation", "sac-base", True, 0.9, 0.8, 1.0),                 # another comparison
    ])
    found = F.motion_goal_findings(summary).set_index("variant")
    assert list(found.index) == ["sac-paper", "sac-motion", "sac-velocity"]
    assert found.loc["sac-paper", "is_reference"] and found.loc["sac-paper", "collisions_met"] is None
    assert found.loc["sac-motion", "goal_met"] and found.loc["sac-motion", "collisions_met"]
    assert found.loc["sac-motion", "ratio"] == pytest.approx(0.5)
    assert not found.loc["sac-velocity", "goal_met"] and not found.loc["sac-velocity", "collisions_met"]
    assert found.loc["sac-velocity", "ratio"] == pytest.approx(0.21 / (40 / 150))
    lines = F.motion_goal_sentences(F.motion_goal_findings(summary))
    assert lines[0] == ("sac-paper (the paper's state), 3 seed(s): goal 56 % [46 %, 66 %], below the aim of 75 %; "
                        "rear-end and side collisions in 40 of 150 episodes (0.267 an episode).")
    assert lines[1].endswith("against 40 of 150 (0.267): 0.50 times the paper's state's, within the aim of at most "
                             "0.5 times.")
    assert "at or above the aim of 75 %" in lines[1] and "above the aim of at most 0.5 times" in lines[2]
    none = pd.DataFrame([row("sac-paper", True, 0.5, 0, 0), row("sac-motion", False, 0.5, 3, 0)])
    assert "where the paper's state had none" in F.motion_goal_sentences(F.motion_goal_findings(none))[1]
    assert F.motion_goal_sentences(F.motion_goal_findings(summary[summary.comparison == "shape"]))[0].startswith(
        "No finished runs of the paper's state")
    with pytest.raises(ValueError, match=r"lacks the column\(s\) \['side'\]"):
        F.motion_goal_findings(summary.drop(columns="side"))


def test_the_retrained_table_is_set_against_its_aims():
    paper = dict(zip(CHECKPOINTS, (0.80, 0.52, 0.38, 0.08, 0.0)))
    rows = [cell("DDQN", "selected", c, share=paper[c] + 0.01, paper=paper[c]) for c in CHECKPOINTS]  # above everywhere
    rows += [cell("DDQN", "last", c, share=0.0, paper=paper[c]) for c in CHECKPOINTS]  # not the published agent
    rows += [cell("SAC", "last", c, share=s, low=s - 0.1, high=s + 0.1, paper=p)
             for c, s, p in zip(CHECKPOINTS, (0.9, 0.8, 0.7, 0.6, 0.6), (0.86, 0.80, 0.74, 0.64, 0.58))]
    empty = pd.DataFrame([failure_row("DDQN s0", 50, 0, 0, 0, 0), failure_row("DDQN s1", 0, 0, 50, 0, 0),
                          failure_row("SAC s0", 50, 0, 0, 0, 0)])
    found = F.plan_goal_findings(pd.DataFrame(rows), empty)
    assert list(zip(found.label, found.met)) == [("DDQN", True), ("TD3", None), ("SAC", False), ("DDQN", False),
                                                 ("SAC", False)]
    lines = F.plan_goal_sentences(found)
    assert lines[0] == "DDQN, at or above the paper at every checkpoint: met (selected agent); at or above at all 5 checkpoints."
    assert lines[1] == "TD3, at or above the paper at every checkpoint: not judged; no runs on dense traffic."
    assert lines[2] == ("SAC, at or above the paper at every checkpoint: not met (last agent); below at second_exit "
                        "(70 % against 74 %) and desired_exit (60 % against 64 %).")
    assert lines[3] == ("DDQN, the goal of the empty roundabout in every seed: not met; test episodes at the goal: "
                        "s0 50 of 50, s1 0 of 50.")
    assert lines[4] == "SAC, a goal share of at least 75 %: not met (last agent); 60 % [50 %, 70 %] on dense traffic."
    with pytest.raises(ValueError, match="a failure table"):
        F.plan_goal_findings(pd.DataFrame(rows), pd.DataFrame({"run": []}))
