"""The shipped results (data/results): complete, consistent with their own episodes, and
repeatable: evaluating a shipped agent on a listed evaluation seed drives the episode that
the table counts, through `evaluate` and through the demo."""

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from drlurban.agents.evaluation import evaluate, scored_in_float64
from drlurban.task.vocabulary import TEST, episode_seed
from arithmetic import rounds_as_the_shipped_runs, warn_other_cpu
from drlurban.experiments.demo import replay_verdict, run_episode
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
    variant = f"-{job['variant']}" if job.get("variant") else ""  # the plan's motion row: sac-dense-motion-s0
    assert run.name == f"{job['algo']}-{job['scenario']}{variant}-s{job['seed']}"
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
    assert_repeats(snapshot, pd.read_csv(snapshot / "episodes.csv").head(1), summary["evaluation_seed"])


def assert_repeats(run: Path, published: pd.DataFrame, seed: int) -> pd.DataFrame:
    """Evaluating `run` again on the seeds of `published` (its first episodes) drives them:
    the published episodes themselves where the run was scored in float64 or this CPU rounds
    as the one that made them (tests/arithmetic.py), else the same episodes twice on this CPU
    (with a warning)."""
    again = pd.DataFrame(evaluate(run, episodes=len(published), seed=seed)["per_episode"])
    assert list(again["seed"]) == list(published["seed"])
    if rounds_as_the_shipped_runs() or scored_in_float64(run):
        expected = published
    else:
        expected = pd.DataFrame(evaluate(run, episodes=len(published), seed=seed)["per_episode"])
        warn_other_cpu(f"{run.name}'s episodes")
    for column in ("seed", "length", "checkpoint", "termination"):
        assert list(again[column]) == list(expected[column])
    assert list(again["return"]) == pytest.approx(list(expected["return"]), rel=1e-9)
    return again


def test_evaluating_the_shipped_sac_agent_repeats_its_published_episodes():
    run = RESULTS / "sac-dense-s0"
    summary = json.loads((run / "summary.json").read_text())
    assert_repeats(run, pd.read_csv(run / "episodes.csv").head(2), summary["evaluation_seed"])


def test_the_demo_drives_the_published_episode_of_its_seed():
    """The demo drives the episode `evaluate` drives on the same seed (on any CPU), which is
    the published one on a CPU that rounds as the one that made it."""
    run = RESULTS / "sac-dense-s0"
    first = pd.read_csv(run / "episodes.csv").iloc[0]
    frames, info, total = run_episode("dense", int(first["seed"]), run)
    summary = json.loads((run / "summary.json").read_text())
    evaluated = assert_repeats(run, pd.read_csv(run / "episodes.csv").head(1), summary["evaluation_seed"]).iloc[0]
    assert len(frames) - 1 == evaluated["length"] and info["checkpoint"] == evaluated["checkpoint"]
    assert total == pytest.approx(evaluated["return"], rel=1e-9)
    same = len(frames) - 1 == first["length"] and info["termination"] == first["termination"]
    assert same or not (rounds_as_the_shipped_runs() or scored_in_float64(run))
    verdict = replay_verdict(first, frames, info, total, run)
    assert verdict.startswith("the replay is the recorded episode" if same else "the replay is not the recorded episode")
    assert replay_verdict(first, frames[:10], {"termination": None}, 0.0).startswith("only the first 9 decisions")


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
    readme = tmp_path / "README.md"
    readme.write_text((ROOT / "README.md").read_text())
    script.main(["--results", str(copy), "--readme", str(readme)])
    assert (copy / "README.md").read_text() == (shipped / "README.md").read_text()
    # the project README's results are the script's too, and nothing around them changes
    assert readme.read_text() == (ROOT / "README.md").read_text()
    block = script.readme_results(script.load_runs(shipped))
    assert block in readme.read_text() and block.startswith(script.README_BEGIN) and block.endswith(script.README_END)
    readme.write_text("no markers here")
    with pytest.raises(SystemExit, match="must hold the marker lines"):
        script.main(["--results", str(copy), "--readme", str(readme)])
    from drlurban.experiments import reproduce

    monkeypatch.setattr(reproduce, "study_choices", lambda results=None: {"ddqn_empty": "ddqn-empty-steer7",
                                                                           "perception": None})
    for summary_path in copy.glob("*/summary.json"):  # the plan's runs: each published a selected agent
        summary = json.loads(summary_path.read_text())
        summary_path.write_text(json.dumps({**summary, "selection": {"selected_step": summary["job"]["steps"]}}))
    script.main(["--results", str(copy)])
    head = (copy / "README.md").read_text().split("## Episode streams")[0]
    assert head.startswith(f"# The retrained table (in progress)\n\nWritten by `python scripts/write_results_readme.py "
                           f"--results {copy}` from the runs in this folder")
    assert "ddqn_empty: ddqn-empty-steer7; perception: not chosen yet (unfinished)" in head
    assert "10 seeds a row on\ndense traffic, 100 test episodes a seed, 200 000 decisions a run, 300 000 for td3" in head
    assert "which replaces `data/results/` once every run is here" in head and "shipped VAE" not in head
    retrained = (copy / "README.md").read_text()
    assert "saved no agent during training" not in retrained and "## Episode streams" in retrained
    assert not script.plan_complete(script.load_runs(copy)), "3 seeds of 10, and studies unfinished"
    names = sorted(p.name for p in copy.iterdir() if p.is_dir())  # every job of the plan there: no longer in progress
    monkeypatch.setattr(script, "plan_complete", lambda runs: sorted(run["folder"].name for run in runs) == names)
    script.main(["--results", str(copy)])
    assert (copy / "README.md").read_text().startswith("# The retrained table\n\n")


def _snapshot_table():
    import importlib.util

    spec = importlib.util.spec_from_file_location("snapshot_table", ROOT / "scripts" / "snapshot_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_snapshot_table_is_what_its_script_writes():
    script = _snapshot_table()
    assert script.START + "\n" + script.markdown() + "\n" + script.END in script.README.read_text()


def test_a_snapshot_is_paired_only_with_the_same_run_trained_on(tmp_path, monkeypatch):
    script = _snapshot_table()
    snapshot = ROOT / "data" / "snapshots" / "sac-empty-s0-40k"
    monkeypatch.setattr(script, "RESULTS", tmp_path)
    assert script.later(snapshot) == "none: no sac-empty-s0 in data/results"
    run = tmp_path / "sac-empty-s0"
    shutil.copytree(ROOT / "data" / "results" / "sac-empty-s0", run, ignore=shutil.ignore_patterns("*.pt"))
    assert script.later(snapshot) == "200k: goal in 50 of 50"
    config = json.loads((run / "config.json").read_text())
    config["env_kwargs"]["config"] = {"observation_config": {"vae": "data/vae-paper/vae.pt"}}  # a retrained run
    (run / "config.json").write_text(json.dumps(config))
    assert script.later(snapshot) == "none: data/results/sac-empty-s0 is another run (other settings)"
    episodes = pd.DataFrame({"checkpoint_name": ["goal", "desired_exit", "goal"], "termination": ["goal", "time_limit", "goal"],
                             "length": [210, 500, 214]})
    assert script.endings(episodes) == ("2 of 3 reach goal and end by goal (210 to 214 decisions); "
                                        "1 of 3 reach desired_exit and end at the time limit (500 decisions)")


def test_a_scripts_part_of_a_file_goes_between_its_markers_or_nowhere():
    from drlurban.experiments.marked_text import replace_between

    text = "prose\n<!-- a -->\nold\n<!-- b -->\nmore prose\n"
    assert replace_between(text, "<!-- a -->", "<!-- b -->", "\nnew\n", "f.md") == "prose\n<!-- a -->\nnew\n<!-- b -->\nmore prose\n"
    for bad in ("prose only\n", text + "<!-- a -->\n", "<!-- b -->\n<!-- a -->\n"):
        with pytest.raises(ValueError, match=r"f.md must hold the marker lines '<!-- a -->' and '<!-- b -->' once each, in that order"):
            replace_between(bad, "<!-- a -->", "<!-- b -->", "new", "f.md")


def test_a_script_rewriting_a_file_without_its_markers_stops_and_leaves_it_as_it_was(tmp_path):
    from drlurban.experiments.marked_text import rewrite_between

    written = tmp_path / "f.md"
    written.write_text("prose\n<!-- a -->\nold\n<!-- b -->\n")
    rewrite_between(written, "<!-- a -->", "<!-- b -->", "\nnew\n")
    assert written.read_text() == "prose\n<!-- a -->\nnew\n<!-- b -->\n"
    written.write_text("prose only\n")
    with pytest.raises(SystemExit, match=r"f.md must hold the marker lines"):
        rewrite_between(written, "<!-- a -->", "<!-- b -->", "\nnew\n")
    assert written.read_text() == "prose only\n"
