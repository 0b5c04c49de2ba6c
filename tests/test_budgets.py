"""The plan's training budgets: 200k decisions a run, longer on dense traffic where a row's
learning curve still rose at 200k (drlurban/experiments/budgets.py), and the README's table of
the evidence is the rule's reading of it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drlurban.experiments import budgets, reproduce
from drlurban.experiments.statistics import rise_interval

ROOT = Path(__file__).resolve().parent.parent


def test_a_rise_interval_resamples_runs_then_each_window_s_evaluations():
    flat = [np.array([0.2, 0.4, 0.3])] * 4
    rise, low, high = rise_interval(flat, flat)
    assert rise == 0.0 and low < 0 < high, "a flat curve's interval holds 0"
    rise, low, high = rise_interval(flat, [w + 0.3 for w in flat])
    assert rise == pytest.approx(0.3) and 0 < low < 0.3 < high, "a clear rise's interval is above 0"
    # one run that rose a lot and three that did not: the runs' spread keeps the interval over 0
    rise, low, high = rise_interval(flat, [flat[0] + 0.8] + flat[1:])
    assert rise == pytest.approx(0.2) and low <= 0.0 < high
    assert rise_interval([[0.1]], [[0.3]])[1:] == pytest.approx((0.2, 0.2)), "one evaluation a window: no spread"
    with pytest.raises(ValueError, match="need the same runs before and after"):
        rise_interval(flat, flat[:2])
    with pytest.raises(ValueError, match="at least one evaluation in each window"):
        rise_interval([[0.1], []], [[0.2], [0.3]])


def fake_curve(folder: Path, goal_before: float, goal_after: float, steps: int = 200_000) -> Path:
    folder.mkdir(parents=True)
    step = np.arange(5_000, steps + 1, 5_000)
    goal = np.where(step <= 150_000, goal_before, goal_after) + 0.02 * np.sin(step / 5_000)
    goal[step <= 100_000] = 0.0  # the first half does not count
    pd.DataFrame({"step": step, "reach_goal": goal}).to_csv(folder / "progress.csv", index=False)
    return folder


def evidence_of(tmp_path, monkeypatch, curves: dict, steps: int = 200_000) -> pd.DataFrame:
    """`extract_evidence` of fake runs: {row: [(goal before, goal after), ...]}."""
    evidence = {row: tuple(fake_curve(tmp_path / f"{row}-s{k}", *goals, steps=steps).name for k, goals in enumerate(runs))
                for row, runs in curves.items()}
    monkeypatch.setattr(budgets, "EVIDENCE", evidence)
    return budgets.extract_evidence(tmp_path)


def test_the_rule_reads_the_two_windows_and_lengthens_only_a_rising_row(tmp_path, monkeypatch):
    evidence = evidence_of(tmp_path, monkeypatch, {"up": [(0.2, 0.3 + 0.05 * k) for k in range(3)],
                                                   "flat": [(0.5 + 0.1 * k, 0.5 + 0.1 * k) for k in range(3)]})
    assert evidence["step"].min() == 105_000 and evidence["step"].max() == 200_000 and len(evidence) == 6 * 20
    up = budgets.late_rise(evidence, "up")
    assert up.runs == ("up-s0", "up-s1", "up-s2") and up.before == pytest.approx((0.2, 0.2, 0.2), abs=0.02) and up.rising
    assert budgets.rule_steps(up) == budgets.LONGER_STEPS == 300_000
    level = budgets.late_rise(evidence, "flat")
    assert not level.rising and budgets.rule_steps(level) == budgets.BASE_STEPS == 200_000
    with pytest.raises(ValueError, match=r"no evidence for row 'td3'; the rows with some: \['flat', 'up'\]"):
        budgets.late_rise(evidence, "td3")
    with pytest.raises(ValueError, match="short-s0 trained 100,000 decisions; the rule reads runs of 200,000"):
        evidence_of(tmp_path, monkeypatch, {"short": [(0.2, 0.3)]}, steps=100_000)


def test_the_evidence_file_is_what_the_rule_read_of_the_runs_still_there():
    """Each run of the evidence file that is still the run read (200k decisions) gives exactly
    its rows; a replaced one (another budget) keeps its rows in the file only."""
    kept = budgets.read_evidence()
    assert {row: tuple(dict.fromkeys(kept.loc[kept.row == row, "run"])) for row in kept.row.unique()} == budgets.EVIDENCE
    checked = 0
    for run, rows in kept.groupby("run", sort=False):
        progress = pd.read_csv(ROOT / run / "progress.csv") if (ROOT / run / "progress.csv").exists() else None
        if progress is None or progress["step"].max() != budgets.BASE_STEPS:
            continue
        inside = progress[(progress.step > 100_000) & (progress.step <= 200_000)].dropna(subset=["reach_goal"])
        assert rows["step"].tolist() == inside["step"].tolist(), run
        assert rows["reach_goal"].to_numpy() == pytest.approx(inside["reach_goal"].to_numpy(), rel=1e-12), run
        checked += 1
    assert checked >= len(kept.run.unique()) - 3, "only the shipped TD3 runs may have been replaced"


def test_each_row_s_budget_is_the_rule_s_verdict_on_its_evidence():
    assert set(budgets.DENSE_STEPS) == set(budgets.EVIDENCE) == {row.key for row in reproduce.ROWS if "dense" in row.scenarios}
    evidence = budgets.read_evidence()
    for row in budgets.EVIDENCE:
        assert budgets.rule_steps(budgets.late_rise(evidence, row)) == budgets.DENSE_STEPS[row], row
    chosen = reproduce.study_choices()["perception"]  # the motion row reads the state it trains
    assert budgets.EVIDENCE["sac-motion"] == tuple(f"data/ablations/sac-dense-{chosen[len('sac-'):]}-s{k}" for k in range(3))
    assert budgets.steps("td3", "empty") == budgets.steps("ddpg", "empty") == budgets.BASE_STEPS
    with pytest.raises(ValueError, match="no dense-traffic budget for row 'ddpg'; the rows with one: "):
        budgets.steps("ddpg", "dense")


def test_the_readme_s_budget_table_is_the_script_s_output():
    spec = importlib.util.spec_from_file_location("budget_table", ROOT / "scripts" / "budget_table.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    readme = (ROOT / "README.md").read_text()
    assert f"{script.START}\n{script.checked_markdown(budgets.read_evidence())}\n{script.END}" in readme, \
        "run python scripts/budget_table.py"


def test_extracting_from_a_replaced_run_is_refused_and_the_evidence_kept(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("budget_table", ROOT / "scripts" / "budget_table.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    fake_curve(tmp_path / "data" / "results" / "td3-dense-s0", 0.2, 0.3, steps=300_000)  # retrained, longer
    monkeypatch.setattr(budgets, "EVIDENCE", {"td3": ("data/results/td3-dense-s0",)})
    monkeypatch.setattr(script, "ROOT", tmp_path)
    kept = tmp_path / budgets.EVIDENCE_FILE
    kept.parent.mkdir(parents=True)
    kept.write_text("row,run,step,reach_goal\n")
    with pytest.raises(SystemExit, match=r"td3-dense-s0 trained 300,000 decisions; the rule reads runs of 200,000 .*"
                                         r"data/budgets/evidence.csv is left as it is"):
        script.main(["--extract"])
    assert kept.read_text() == "row,run,step,reach_goal\n"
