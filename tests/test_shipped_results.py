"""The shipped results (data/results): complete, consistent with their own episodes, and
repeatable: evaluating a shipped agent on a listed evaluation seed drives the episode that
the table counts, through `evaluate` and through the demo."""

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from drlurban.agents.evaluation import evaluate
from drlurban.task.vocabulary import TEST, episode_seed
from drlurban.experiments.demo import run_episode
from drlurban.task.route import CHECKPOINTS

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "data" / "results"
RUNS = sorted(p.parent for p in RESULTS.glob("*/summary.json"))
SNAPSHOTS = sorted(p.parent for p in (RESULTS.parent / "snapshots").glob("*/summary.json"))


def test_the_shipped_sac_agent_is_there():
    assert RESULTS / "sac-dense-s0" in RUNS


@pytest.mark.parametrize("run", RUNS, ids=[r.name for r in RUNS])
def test_a_shipped_run_is_complete_and_its_summary_counts_its_episodes(run):
    assert {"config.json", "episodes.csv", "model.pt", "progress.csv", "summary.json"} <= {p.name for p in run.iterdir()}
    summary = json.loads((run / "summary.json").read_text())
    job = summary["job"]
    assert run.name == f"{job['algo']}-{job['scenario']}-s{job['seed']}"
    episodes = pd.read_csv(run / "episodes.csv")
    assert len(episodes) == summary["episodes"] == job["episodes"]
    for k, name in enumerate(CHECKPOINTS, start=1):
        assert summary["reach"][name] == pytest.approx((episodes["checkpoint"] >= k).mean())
    assert summary["terminations"] == episodes["termination"].value_counts().to_dict()
    assert summary["evaluation_seed"] == 10_000 + job["seed"]
    assert list(episodes["seed"][:3]) == [episode_seed(summary["evaluation_seed"], TEST, i) for i in range(3)]
    progress = pd.read_csv(run / "progress.csv")
    assert progress["step"].iloc[-1] == job["steps"] and progress["step"].is_monotonic_increasing


@pytest.mark.parametrize("snapshot", SNAPSHOTS, ids=[s.name for s in SNAPSHOTS])
def test_a_snapshot_is_an_earlier_budget_of_a_shipped_run_and_repeats_its_episode(snapshot):
    """data/snapshots/<run>-<k>k: the run at k thousand decisions, which stood before the goal
    (notebook 09); evaluating it again drives its published episode."""
    summary = json.loads((snapshot / "summary.json").read_text())
    job = summary["job"]
    run = RESULTS / f"{job['algo']}-{job['scenario']}-s{job['seed']}"
    assert snapshot.name == f"{run.name}-{job['steps'] // 1000}k" and run in RUNS
    assert job["steps"] < json.loads((run / "summary.json").read_text())["job"]["steps"]
    published = pd.read_csv(snapshot / "episodes.csv").head(1)
    again = pd.DataFrame(evaluate(snapshot, episodes=1, seed=summary["evaluation_seed"])["per_episode"])
    for column in ("seed", "length", "checkpoint", "termination"):
        assert list(again[column]) == list(published[column])
    assert list(again["return"]) == pytest.approx(list(published["return"]), rel=1e-9)


def test_evaluating_the_shipped_sac_agent_repeats_its_published_episodes():
    run = RESULTS / "sac-dense-s0"
    published = pd.read_csv(run / "episodes.csv").head(2)
    summary = json.loads((run / "summary.json").read_text())
    again = pd.DataFrame(evaluate(run, episodes=2, seed=summary["evaluation_seed"])["per_episode"])
    for column in ("seed", "length", "checkpoint", "termination"):
        assert list(again[column]) == list(published[column])
    assert list(again["return"]) == pytest.approx(list(published["return"]), rel=1e-9)


def test_the_demo_drives_the_published_episode_of_its_seed():
    run = RESULTS / "sac-dense-s0"
    first = pd.read_csv(run / "episodes.csv").iloc[0]
    frames, info, total = run_episode("dense", int(first["seed"]), run)
    assert len(frames) - 1 == first["length"] and info["checkpoint"] == first["checkpoint"]
    assert total == pytest.approx(first["return"], rel=1e-9)


def test_the_results_readmes_are_what_their_script_writes(tmp_path, monkeypatch):
    """data/results/README.md is the script's output for the shipped runs, and the retrained
    table's head names the plan's seeds, episodes and the studies' choices."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("write_results_readme", ROOT / "scripts" / "write_results_readme.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    shipped = ROOT / "data" / "results"
    copy = tmp_path / "results"
    shutil.copytree(shipped, copy, ignore=shutil.ignore_patterns("model.pt"))
    script.main(["--results", str(copy)])
    assert (copy / "README.md").read_text() == (shipped / "README.md").read_text()
    from drlurban.experiments import reproduce

    monkeypatch.setattr(reproduce, "study_choices", lambda results=None: {"ddqn_empty": "ddqn-empty-steer7",
                                                                           "perception": None})
    script.main(["--retraining", "--results", str(copy)])
    head = (copy / "README.md").read_text().split("## Episode streams")[0]
    assert head.startswith("# The retrained table (in progress)")
    assert "ddqn_empty: ddqn-empty-steer7; perception: not chosen yet (unfinished)" in head
    assert "10 seeds a row on\ndense traffic, 100 test episodes a seed" in head
