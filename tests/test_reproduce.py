"""The reproduction's runner and its success table."""

import json
import os
import re
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sweeps import KillAtFirstCheckpoint, assert_same_results, tiny_job

from drlurban.__main__ import main
from drlurban.agents.run_folder import committed_step
from drlurban.experiments.jobs import (Job, RunFailed, SettingsChanged, candidates, published, run_job, select_agent,
                                      settings_changes)
from drlurban.experiments.local_runner import LocalRunner
from drlurban.experiments import reproduce
from drlurban.experiments.reproduce import (EMPTY_SEEDS, PLAN_PRECISION, PLAN_SEEDS, PLAN_VAE, ROWS, TEST_EPISODES,
                                            StudyUnfinished, plan)
from drlurban.experiments.runners import make_runner
from drlurban.experiments.run_log import log_path
from drlurban.experiments.results_table import (curve_folders, failure_table, format_failures, format_table, load_runs,
                                                 success_table)
from drlurban.experiments.statistics import compare_with_published, two_level_interval, wilson
from drlurban.task.vocabulary import VALIDATION, episode_seed


F64 = {"precision": PLAN_PRECISION}  # the plan's jobs' arithmetic of the encoder and greedy actions


def fake_run(tmp_path, algo, seed, checkpoints, scenario="dense", steps=None, variant=""):
    folder = tmp_path / f"{algo}-{scenario}{'-' + variant if variant else ''}-s{seed}"
    folder.mkdir()
    pd.DataFrame({"checkpoint": checkpoints}).to_csv(folder / "episodes.csv", index=False)
    job = {"algo": algo, "scenario": scenario, "seed": seed, "variant": variant} | ({} if steps is None else {"steps": steps})
    (folder / "summary.json").write_text(json.dumps({"job": job}))


def test_success_table_counts_each_checkpoint_and_sits_beside_the_paper(tmp_path):
    fake_run(tmp_path, "sac", 0, [5] * 6 + [2] * 4)  # 60 % reach the goal
    fake_run(tmp_path, "sac", 1, [5] * 4 + [1] * 6)  # 40 %
    fake_run(tmp_path, "td3", 0, [1] * 10)
    fake_run(tmp_path, "td3", 1, [0] * 10, scenario="empty")
    table = success_table(load_runs(tmp_path))
    sac = table[table.algo == "SAC"].set_index("checkpoint")
    assert sac.loc["entrance", "share"] == 1.0
    assert sac.loc["second_exit", "share"] == pytest.approx(0.5)  # (0.6 + 0.4) / 2
    assert sac.loc["goal", "share"] == pytest.approx(0.5) and sac.loc["goal", "paper"] == 0.58
    assert sac.loc["goal", "seeds"] == 2 and sac.loc["goal", "episodes"] == 20
    td3 = table[table.algo == "TD3"].set_index("checkpoint")
    assert td3.loc["entrance", "share"] == 1.0 and td3.loc["first_exit", "share"] == 0.0
    assert td3.loc["first_exit", "high"] == pytest.approx(wilson(0, 10)[1])  # one seed: Wilson
    text = format_table(table)
    assert "| goal | 50% [" in text and "58%" in text
    empty = success_table(load_runs(tmp_path), "empty").set_index("checkpoint")
    assert empty.loc["entrance", "share"] == 0.0 and empty["paper"].isna().all()  # Table I is of dense traffic
    assert "| entrance | 0% [0%, " in format_table(empty.reset_index()) and "paper" not in format_table(empty.reset_index())


def test_success_table_never_pools_runs_of_different_budgets(tmp_path):
    fake_run(tmp_path, "sac", 0, [5] * 10, steps=100_000)
    fake_run(tmp_path, "sac", 1, [0] * 10, steps=40_000)
    fake_run(tmp_path, "td3", 0, [1] * 10, steps=40_000)
    table = success_table(load_runs(tmp_path))
    goal = table[table.checkpoint == "goal"].set_index("label")
    assert list(goal.index) == ["SAC 40k", "SAC 100k", "TD3"]
    assert goal.loc["SAC 100k", "share"] == 1.0 and goal.loc["SAC 40k", "share"] == 0.0
    assert goal.loc["SAC 100k", "seeds"] == 1 and goal.loc["SAC 100k", "paper"] == 0.58
    text = format_table(table)
    assert ("| checkpoint | SAC 40k last [95% CI] | vs paper | SAC 100k last [95% CI] | vs paper | SAC paper "
            "| TD3 last [95% CI] | vs paper | TD3 paper |") in text
    assert ("| goal | 0% [0%, 28%] | below | 100% [72%, 100%] | above | 58% | 0% [0%, 28%] | not distinguishable "
            "| 0% |") in text
    assert "these runs saved no other agent, so none was selected" in text
    assert "SAC: 1 seed(s) x 100k decisions, 10 test episodes a seed" in text
    assert "TD3: 1 seed(s) x 40k decisions, 10 test episodes a seed" in text
    folders = curve_folders(load_runs(tmp_path))
    assert folders == {"SAC 40k": [tmp_path / "sac-dense-s1"], "SAC 100k": [tmp_path / "sac-dense-s0"],
                       "TD3": [tmp_path / "td3-dense-s0"]}


def test_the_motion_row_is_labelled_as_ours_beside_the_paper_row_and_never_pooled_with_it(tmp_path):
    fake_run(tmp_path, "sac", 0, [5] * 6 + [2] * 4)
    fake_run(tmp_path, "sac", 0, [5] * 9 + [2] * 1, variant="motion")
    fake_run(tmp_path, "sac", 1, [5] * 7 + [2] * 3, variant="motion")
    table = success_table(load_runs(tmp_path))
    goal = table[table.checkpoint == "goal"].set_index("label")
    assert list(goal.index) == ["SAC", "SAC + motion (ours)"]
    assert goal.loc["SAC", "share"] == pytest.approx(0.6) and goal.loc["SAC + motion (ours)", "share"] == pytest.approx(0.8)
    assert goal.loc["SAC + motion (ours)", "paper"] == 0.58 and goal.loc["SAC + motion (ours)", "seeds"] == 2
    text = format_table(table)
    assert ("| checkpoint | SAC last [95% CI] | vs paper | SAC + motion (ours) last [95% CI] | vs paper | SAC paper |"
            in text)
    assert "SAC + motion (ours): 2 seed(s), 10 test episodes a seed" in text
    assert list(curve_folders(load_runs(tmp_path))) == ["SAC", "SAC + motion (ours)"]


def test_the_table_pools_seeds_at_two_levels_and_compares_each_share_with_the_paper(tmp_path):
    for seed, reached in enumerate((17, 18, 18)):  # first exit: 34 %, 36 %, 36 % of 50
        fake_run(tmp_path, "ddqn", seed, [2] * reached + [1] * (50 - reached))
    first = success_table(load_runs(tmp_path)).set_index("checkpoint").loc["first_exit"]
    seeds = [np.array([2] * k + [1] * (50 - k)) >= 2 for k in (17, 18, 18)]
    assert (first.share, first.low, first.high) == two_level_interval(seeds)
    assert first.low < 0.30 and first.high > 0.41  # not the seeds' 34 to 36 % alone
    versus = compare_with_published(seeds, 0.52, 50)
    assert first.vs_paper == versus.verdict == "below" and first.difference_high == versus.high < 0


def test_a_run_with_a_selected_agent_shows_it_beside_its_last_agent(tmp_path):
    for seed in (0, 1):
        fake_run(tmp_path, "sac", seed, [5] * 8 + [1] * 2)  # the selected agent: goal 80 %
        pd.DataFrame({"checkpoint": [5] * 3 + [1] * 7}).to_csv(tmp_path / f"sac-dense-s{seed}" / "last_episodes.csv",
                                                              index=False)  # the last agent: 30 %
    fake_run(tmp_path, "td3", 0, [1] * 10)  # no selection: its published agent is its last
    table = success_table(load_runs(tmp_path))
    goal = table[table.checkpoint == "goal"].set_index(["label", "agent"])
    assert list(goal.index) == [("SAC", "selected"), ("SAC", "last"), ("TD3", "last")]
    assert goal.loc[("SAC", "selected"), "share"] == 0.8 and goal.loc[("SAC", "last"), "share"] == 0.3
    text = format_table(table)
    assert "| SAC selected [95% CI] | vs paper | SAC last [95% CI] | vs paper | SAC paper |" in text
    assert "selected: the agent chosen among those saved in the last half of training" in text


def test_failure_table_counts_endings_and_collision_kinds_per_run(tmp_path):
    fake_run(tmp_path, "sac", 1, [5, 2, 1], steps=100_000)
    fake_run(tmp_path, "sac", 0, [0, 0], steps=100_000)
    for seed, ends, kinds in [(1, {"goal": 1, "collision": 2}, {"rear_end": 1, "side": 1}),
                              (0, {"off_road": 1, "stuck": 1}, {})]:
        path = tmp_path / f"sac-dense-s{seed}" / "summary.json"
        summary = json.loads(path.read_text()) | {"terminations": ends, "collision_kinds": kinds}
        path.write_text(json.dumps(summary))
    failures = failure_table(load_runs(tmp_path)).set_index("run")
    assert list(failures.index) == ["SAC s0", "SAC s1"]
    assert failures.loc["SAC s1", "end: collision"] == 2 and failures.loc["SAC s1", "collision: rear_end"] == 1
    assert failures.loc["SAC s1", "collision: hit_from_behind"] == 0 and failures.loc["SAC s1", "episodes"] == 3
    assert failures.loc["SAC s0", "end: other"] == 1 and failures.loc["SAC s1", "end: other"] == 0
    assert format_failures(failures.reset_index()).splitlines()[2].startswith("| SAC s0 | 2 | 0 | 0 | 0 | 1 |")


def reach(*shares) -> dict:
    return dict(zip(("entrance", "first_exit", "second_exit", "desired_exit", "goal"), shares))


def test_the_selection_takes_the_best_goal_share_then_the_checkpoints_before_it_then_the_later_agent():
    scores = {20: reach(0.9, 0.8, 0.6, 0.4, 0.40), 40: reach(1.0, 0.9, 0.7, 0.5, 0.40),  # tie at the goal: 40 passes more
              60: reach(1.0, 0.9, 0.7, 0.5, 0.40), 80: reach(1.0, 1.0, 1.0, 1.0, 0.38)}  # 60 ties 40 everywhere: the later
    pool = [(step, Path(f"step-{step}.pt")) for step in scores]
    scored = []

    def score(path):
        scored.append(path.name)
        return {"reach": scores[int(path.stem.split("-")[1])], "return_mean": 0.0}

    step, table = select_agent(pool, score)
    assert step == 60 and scored == [p.name for _, p in pool]  # each candidate scored once, in order
    assert [row["step"] for row in table] == [20, 40, 60, 80] and table[1]["reach"]["desired_exit"] == 0.5
    assert select_agent([(100, Path("a")), (200, Path("b"))], lambda p: {"reach": reach(1, 1, 1, 1, 1.0 if p.name == "a" else 0.5)})[0] == 100
    with pytest.raises(ValueError, match="no agents"):
        select_agent([], score)


def test_the_candidates_are_the_agents_of_the_last_half_and_the_last_one():
    saved = [(step, Path(f"agents/step-{step:07d}.pt")) for step in range(20_000, 200_001, 20_000)]
    pool = candidates(saved, 200_000, Path("model.pt"))
    assert [step for step, _ in pool] == [100_000, 120_000, 140_000, 160_000, 180_000, 200_000]
    assert pool[-1][1] == Path("agents/step-0200000.pt")
    assert candidates(saved[:9], 200_000, Path("model.pt"))[-1] == (200_000, Path("model.pt"))  # none saved at the end
    assert candidates([], 300, Path("model.pt")) == [(300, Path("model.pt"))]


def test_a_run_scored_on_another_stream_is_not_published_for_the_job(tmp_path):
    job = Job("sac", "dense", 0, 20_000, variant="base", stream="validation")
    folder = tmp_path / job.name
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps({"job": {"steps": 20_000}}))  # names no stream: the test stream
    assert published(job, tmp_path) is None and published(replace(job, stream="test"), tmp_path) is not None
    (folder / "summary.json").write_text(json.dumps({"job": {"steps": 20_000}, "stream": "validation"}))
    assert published(job, tmp_path) is not None
    with pytest.raises(ValueError, match="accepted: \\['test', 'validation'\\]"):
        Job("sac", "dense", 0, 100, stream="training")
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match=f"selection_episodes must be a whole number >= 1, got {bad!r}"):
            Job("sac", "dense", 0, 100, selection_episodes=bad)
    with pytest.raises(ValueError, match="episodes must be a whole number >= 1, got -5"):
        Job("sac", "dense", 0, 100, episodes=-5)


CHOSEN = {"ddqn_empty": "ddqn-empty-kappa02", "perception": "sac-vae_paper_motion", "sac_entropy": "sac-vae_paper",
          "ddqn_dense": "ddqn-vae_paper_kappa02"}


def test_the_plan_retrains_every_row_on_the_paper_budget_vae_seed_by_seed():
    jobs = plan(choices=CHOSEN)
    names = [job.name for job in jobs]
    assert len(names) == len(set(names)) == 4 * PLAN_SEEDS + 3 * EMPTY_SEEDS + 1
    assert all(job.overrides == F64 for job in jobs if job.algo == "sac")  # sac_entropy kept the fixed alpha
    assert {"sac-dense-s9", "td3-dense-s9", "ddqn-dense-s9", "sac-dense-motion-s9", "sac-empty-s2", "td3-empty-s2",
            "ddqn-empty-s2", "ddpg-empty-s0"} <= set(names)
    assert names[:8] == ["sac-dense-s0", "td3-dense-s0", "ddqn-dense-s0", "sac-dense-motion-s0", "sac-empty-s0",
                         "td3-empty-s0", "ddqn-empty-s0", "ddpg-empty-s0"]  # every row's seed 0 first
    assert [job.seed for job in jobs] == sorted(job.seed for job in jobs)
    assert all(job.episodes == TEST_EPISODES == 100 and job.stream == "test" for job in jobs)
    # 200k decisions a run; TD3's and the motion row's dense runs 300k, their curves still rising at 200k
    assert {job.name: job.steps for job in jobs if job.steps != 200_000} == {
        f"{row}-s{seed}": 300_000 for row in ("td3-dense", "sac-dense-motion") for seed in range(PLAN_SEEDS)}
    assert PLAN_VAE == "data/vae-paper/vae.pt"
    for job in jobs:
        vae = job.env_config.get("observation_config", {}).get("vae")
        assert vae == (None if job.algo == "ddpg" else PLAN_VAE), job.name
        # scored in float64, encoder and greedy actions: the published episodes repeat on any CPU
        assert job.overrides["precision"] == PLAN_PRECISION == "float64", job.name
        assert job.env_config.get("observation_config", {}).get("precision") == (None if job.algo == "ddpg" else "float64")
        assert job.env_kwargs()["observation"] == ("front" if job.algo == "ddpg" else "latent")
    ddqn = [job for job in jobs if job.algo == "ddqn"]
    assert all(job.overrides == {"temperature": 0.2, **F64} for job in ddqn)  # each scenario's study kept kappa 0.2
    motion = [job for job in jobs if job.variant == "motion"]
    assert len(motion) == PLAN_SEEDS and all(job.env_config["observation_config"]["motion"] ==
                                             ["speed", "steering", "latent_change"] for job in motion)
    assert all(job.overrides == F64 and set(job.env_config) == {"observation_config"}
               for job in jobs if job.algo in ("sac", "td3") and not job.variant)
    learned = plan(only="sac,sac-motion", seeds=2, choices={**CHOSEN, "sac_entropy": "sac-vae_paper_alpha"})
    assert [(job.name, job.overrides) for job in learned] == [
        ("sac-dense-s0", {"learn_alpha": True, **F64}), ("sac-dense-motion-s0", F64),
        ("sac-empty-s0", {"learn_alpha": True, **F64}), ("sac-dense-s1", {"learn_alpha": True, **F64}),
        ("sac-dense-motion-s1", F64), ("sac-empty-s1", {"learn_alpha": True, **F64})]
    quick = plan(quick=True, choices={})  # a smoke test needs no study
    assert len(quick) == 8 and all(job.steps < 10_000 for job in quick)


def test_the_studies_choices_set_what_the_paper_leaves_open():
    steer7 = [job for job in plan(only="ddqn", choices={**CHOSEN, "ddqn_empty": "ddqn-empty-steer7"}) if job.scenario == "empty"]
    assert len(steer7) == EMPTY_SEEDS
    assert all(job.env_config["discrete_steering"] == [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3] and job.overrides == F64
               and job.env_config["observation_config"] == {"vae": PLAN_VAE, **F64} for job in steer7)
    velocity = plan(only="sac-motion", choices={**CHOSEN, "perception": "sac-vae_paper_velocity"})
    assert [job.name for job in velocity] == [f"sac-dense-motion-s{s}" for s in range(PLAN_SEEDS)]
    assert velocity[0].env_config["observation_config"] == {"vae": "data/vae-velocity-paper/vae.pt", **F64,
                                                            "birdview": {"velocity_horizon": 1.0}}
    assert plan(only="sac-motion", choices={**CHOSEN, "perception": "sac-vae_paper"}) == []  # the paper's state won
    assert [job.name for job in plan(only="td3", seeds=2, choices={})] == ["td3-dense-s0", "td3-empty-s0",
                                                                          "td3-dense-s1", "td3-empty-s1"]
    # DDQN's runs on each scenario take the study run there: ddqn_dense on dense traffic, ddqn_empty without traffic
    both = plan(only="ddqn", seeds=1, choices={**CHOSEN, "ddqn_empty": "ddqn-empty-steer7",
                                                "ddqn_dense": "ddqn-vae_paper_kappa02_gamma099"})
    assert [(job.name, job.overrides, job.env_config.get("discrete_steering")) for job in both] == [
        ("ddqn-dense-s0", {"temperature": 0.2, "gamma": 0.99, **F64}, None),
        ("ddqn-empty-s0", F64, [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3])]
    assert both[0].env_config == {"observation_config": {"vae": PLAN_VAE, **F64}}
    paper = plan(only="ddqn-dense-s0", choices={**CHOSEN, "ddqn_dense": "ddqn-vae_paper"})
    assert [job.overrides for job in paper] == [F64]  # the paper-faithful settings kept on dense traffic
    assert ROWS[2].studies_on("dense") == ("ddqn_dense",) and ROWS[2].studies_on("empty") == ("ddqn_empty",)
    assert ROWS[0].studies_on("empty") == ("sac_entropy",)  # studied on dense traffic only: it sets both


def test_a_row_whose_study_is_unfinished_is_refused_with_the_command_that_finishes_it(monkeypatch, capsys):
    unfinished = {"ddqn_empty": None, "perception": "sac-vae_paper_motion", "sac_entropy": "sac-vae_paper",
                  "ddqn_dense": "ddqn-vae_paper"}
    with pytest.raises(StudyUnfinished, match=r"row\(s\) \['ddqn'\] .*ablate --only ddqn_empty --workers 2.*"
                                              r"--only sac,td3,sac-motion,ddpg"):
        plan(choices=unfinished)
    assert plan(only="sac,td3,ddpg", choices=unfinished)  # the rows whose studies are finished go ahead
    with pytest.raises(StudyUnfinished, match=r"studies \['ddqn_dense', 'ddqn_empty', 'perception', 'sac_entropy'\]"
                                              r".*--only td3,ddpg"):
        plan(choices={})
    monkeypatch.setattr(reproduce, "study_choices", lambda results=None: unfinished)
    with pytest.raises(SystemExit, match="ablate --only ddqn_empty"):
        main(["reproduce", "--only", "ddqn-dense-s3", "--no-studies"])
    with pytest.raises(ValueError, match=r"--only \['sac-dense-s10'\] matches no row.*'sac-motion'"):
        plan(only="sac-dense-s10", choices=CHOSEN)


def test_the_one_command_runs_the_unfinished_study_first_then_the_rows_it_chooses(tmp_path, monkeypatch, capsys):
    calls = []

    class Recorder:
        def run(self, jobs, results, work):
            calls.append(([job.name for job in jobs], results, jobs))
            return {}

    studies = tmp_path / "ablations"
    studies.mkdir()
    answers = iter([{**CHOSEN, "ddqn_empty": None, "perception": None}, CHOSEN])
    monkeypatch.setattr(reproduce, "make_runner", lambda *args: Recorder())
    monkeypatch.setattr(reproduce, "study_choices", lambda results=None: next(answers))
    monkeypatch.setattr(reproduce.ablations, "write_summary", lambda results: calls.append(("summary", results)))
    main(["reproduce", "--only", "ddqn-dense-s3", "--results", str(tmp_path / "results"), "--ablations", str(studies)])
    (study_names, study_results, _), summary, (names, results, jobs) = calls
    assert study_names == [f"ddqn-empty-{v}-s{s}" for v in ("base", "steer7", "kappa02", "scale01", "eps30k")
                           for s in range(3)] and study_results == studies and summary == ("summary", studies)
    assert names == ["ddqn-dense-s3"] and results == tmp_path / "results" and jobs[0].overrides == {"temperature": 0.2, **F64}
    assert "first the ablation study ['ddqn_empty']" in capsys.readouterr().out


def test_run_job_publishes_complete_results_and_skips_finished_ones(tmp_path):
    job = tiny_job()
    results, work = tmp_path / "results", tmp_path / "work"
    summary = run_job(job, results, work)
    folder = results / job.name
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "episodes.csv", "model.pt", "progress.csv", "summary.json"]
    assert summary["evaluation_seed"] == 10_000 and summary["job"]["steps"] == 300
    assert len(pd.read_csv(folder / "episodes.csv")) == 2
    assert not list(results.glob(".*partial"))
    stamp = (folder / "summary.json").stat().st_mtime_ns
    assert run_job(job, results, work) == summary  # finished: not run again
    assert (folder / "summary.json").stat().st_mtime_ns == stamp
    outcomes = LocalRunner(workers=1).run([job], results, work)
    assert outcomes[job.name] == summary
    # A larger budget trains on from the run's checkpoint and replaces the published job.
    longer = replace(job, steps=400)
    extended = run_job(longer, results, work)
    assert extended["job"]["steps"] == 400
    assert int(pd.read_csv(folder / "progress.csv")["step"].iloc[-1]) == 400


def test_a_run_publishes_the_agent_its_validation_episodes_select_with_the_last_one_beside_it(tmp_path):
    job = tiny_job(agent_every=100)  # agents saved at 100, 200 and 300 decisions: 200 and 300 are the last half
    summary = run_job(job, tmp_path / "results", tmp_path / "work")
    folder = tmp_path / "results" / job.name
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "episodes.csv", "last_episodes.csv", "model.pt",
                                                        "progress.csv", "summary.json"]
    selection = summary["selection"]
    assert [c["step"] for c in selection["candidates"]] == [200, 300] and selection["evaluation_seed"] == 0
    assert selection["evaluation_stream"] == 2 and selection["selected_step"] in (200, 300)
    assert summary["stream"] == "test" and summary["evaluation_seed"] == 10_000 and summary["last"]["step"] == 300
    best = max(selection["candidates"], key=lambda c: ([c["reach"][k] for k in reversed(list(c["reach"]))], c["step"]))
    assert best["step"] == selection["selected_step"]
    assert len(pd.read_csv(folder / "episodes.csv")) == len(pd.read_csv(folder / "last_episodes.csv")) == 2
    runs = load_runs(tmp_path / "results")
    assert list(success_table(runs, "empty")["agent"].unique()) == ["selected", "last"]


def test_an_earlier_agent_selected_on_validation_episodes_is_published_with_its_test_episodes(tmp_path, monkeypatch):
    """The branch where the selection keeps an agent other than the last: the candidates are
    scored on the validation stream, the selected one and the last one on the test stream,
    and each file comes from the agent it names."""
    import drlurban.agents
    from drlurban.experiments.jobs import ENV_ID, stream_base_seed

    real, calls = drlurban.agents.evaluate, []

    def evaluate(agent, *args, **kwargs):  # the real evaluation; the agent saved at 200 wins the selection
        outcome = real(agent, *args, **kwargs)
        calls.append((Path(agent), kwargs["seed"], kwargs["stream"], kwargs["episodes"]))
        if Path(agent).name == "step-0000200.pt" and kwargs["stream"] == VALIDATION:
            outcome["reach"] = {name: 1.0 for name in outcome["reach"]}
        return outcome

    monkeypatch.setattr(drlurban.agents, "evaluate", evaluate)
    job = tiny_job(agent_every=100, selection_episodes=3)
    summary = run_job(job, tmp_path / "results", tmp_path / "work")
    folder, run_dir = tmp_path / "results" / job.name, tmp_path / "work" / job.name
    chosen, last = run_dir / "agents" / "step-0000200.pt", run_dir / "model.pt"
    validation, test = stream_base_seed("validation", job.seed), stream_base_seed("test", job.seed)
    assert [(p.name, s, n, e) for p, s, n, e in calls] == [
        ("step-0000200.pt", *validation, 3), ("step-0000300.pt", *validation, 3),  # the candidates: 200 and 300
        ("step-0000200.pt", *test, 2), ("model.pt", *test, 2)]  # the selected agent, then the last
    assert summary["selection"]["selected_step"] == 200 and summary["last"]["step"] == 300
    assert (folder / "model.pt").read_bytes() == chosen.read_bytes() != last.read_bytes()
    for name, agent in (("episodes.csv", chosen), ("last_episodes.csv", last)):
        again = real(agent, ENV_ID, episodes=2, seed=test[0], stream=test[1], env_kwargs=job.env_kwargs(),
                     csv_path=tmp_path / name)
        assert (folder / name).read_bytes() == (tmp_path / name).read_bytes(), name
        assert again["reach"] == (summary if name == "episodes.csv" else summary["last"])["reach"]


def test_a_run_whose_model_pt_lags_its_checkpoint_is_scored_with_the_checkpoints_agent(tmp_path):
    """A kill inside the final commit can leave model.pt at the agent before it: the job is
    then scored and published with the committed checkpoint's agent, not with the stale copy;
    and a run folder trained beyond the job's budget is refused, not scored as the job's."""
    from drlurban.agents.run_folder import model_path

    job = tiny_job()
    results, work = tmp_path / "results", tmp_path / "work"
    run_job(job, results, work)
    run_dir, published_files = work / job.name, {p.name: p.read_bytes() for p in (results / job.name).iterdir()}
    committed = model_path(run_dir).read_bytes()
    (run_dir / "model.pt").write_bytes(b"stale")  # as if killed between the commit and model.pt's refresh
    summary = run_job(job, tmp_path / "again", work)
    assert (tmp_path / "again" / job.name / "model.pt").read_bytes() == committed == published_files["model.pt"]
    assert (tmp_path / "again" / job.name / "episodes.csv").read_bytes() == published_files["episodes.csv"]
    assert summary["reach"] == json.loads(published_files["summary.json"])["reach"]
    with pytest.raises(SettingsChanged, match=r"trained to step 300, beyond the job's budget of 200"):
        run_job(replace(job, steps=200), tmp_path / "short", work)
    assert not [p for p in results.iterdir() if p.name.startswith(".")]  # no staging folder left behind
    killed = results / f".{job.name}.abc123.partial"  # a publication killed an hour ago, and one in progress now
    busy = results / f".{job.name}.def456.partial"
    for folder in (killed, busy):
        folder.mkdir()
        (folder / "episodes.csv").write_text("x")
    os.utime(killed, (time.time() - 7200, time.time() - 7200))
    from drlurban.experiments.jobs import publish
    publish(job.name, published_files, results)  # the next publication of the job clears the old one only
    assert not killed.exists() and busy.exists()


def test_the_streams_of_a_run_are_kept_apart(tmp_path, monkeypatch):
    """Every episode a job drives starts from a seed of its own stream: training episodes of
    the training stream, evaluations during training of stream 1 on the run's seed, the
    selection's of the validation stream and the published scores' of the test stream (base
    seed + 10000); the four sets of seeds share none."""
    from drlurban.task.env import RoundaboutTask
    from drlurban.task.vocabulary import EVALUATION_DURING_TRAINING, TEST, TEST_SEED_OFFSET, TRAINING

    seeds, reset = [], RoundaboutTask.reset

    def recording_reset(self, *, seed=None, options=None):
        seeds.append(seed)
        return reset(self, seed=seed, options=options)

    monkeypatch.setattr(RoundaboutTask, "reset", recording_reset)
    job = tiny_job(seed=3, agent_every=100, selection_episodes=3)
    run_job(job, tmp_path / "results", tmp_path / "work")
    streams = {"training": (job.seed, TRAINING), "evaluation": (job.seed, EVALUATION_DURING_TRAINING),
               "validation": (job.seed, VALIDATION), "test": (job.seed + TEST_SEED_OFFSET, TEST)}
    of = {episode_seed(base, stream, i): name for name, (base, stream) in streams.items() for i in range(500)}
    assert len(of) == 4 * 500  # no seed in two streams
    used = {s for s in seeds if s is not None}
    assert used <= set(of), f"seeds of no stream: {sorted(used - set(of))[:5]}"
    assert {of[s] for s in used} == set(streams)
    first = lambda name, n: {episode_seed(*streams[name], i) for i in range(n)}
    assert first("validation", 3) <= used and first("test", 2) <= used


def test_a_validation_job_publishes_its_last_agent_scored_on_the_validation_stream(tmp_path):
    job = tiny_job(agent_every=100, stream="validation")  # as the ablations' jobs: no selection, no test episodes
    summary = run_job(job, tmp_path / "results", tmp_path / "work")
    folder = tmp_path / "results" / job.name
    assert not (folder / "last_episodes.csv").exists() and "selection" not in summary and "last" not in summary
    assert (summary["stream"], summary["evaluation_seed"], summary["evaluation_stream"]) == ("validation", 0, 2)
    episodes = pd.read_csv(folder / "episodes.csv")
    assert list(episodes["seed"]) == [episode_seed(0, VALIDATION, i) for i in range(2)]
    assert (folder / "model.pt").read_bytes() == (tmp_path / "work" / job.name / "model.pt").read_bytes()


def test_runs_made_with_other_settings_are_neither_skipped_nor_trained_on(tmp_path):
    """After an agent's default (or a job's override) changes, its published run and its
    checkpoints no longer belong to the job: the runner refuses, naming folder and setting,
    and leaves both as they are."""
    job = tiny_job()
    results, work = tmp_path / "results", tmp_path / "work"
    run_job(job, results, work)
    published = {p.name: p.read_bytes() for p in (results / job.name).iterdir()}
    changed = replace(job, overrides={**job.overrides, "batch_size": 16})
    for attempt in (lambda: run_job(changed, results, work), lambda: LocalRunner(workers=1).run([changed], results, work),
                    lambda: run_job(replace(changed, steps=400), results, work)):
        with pytest.raises(SettingsChanged, match=r"results/sac-empty-s0: config.batch_size: 32 in the run, 16 now") as error:
            attempt()
        assert "work/sac-empty-s0: config.batch_size: 32 in the run, 16 now" in str(error.value)
        assert "move them away" in str(error.value)
    assert {p.name: p.read_bytes() for p in (results / job.name).iterdir()} == published
    other_task = replace(job, env_config={"frame_skip": 2})
    with pytest.raises(SettingsChanged, match=r"env_kwargs.config: '\(unset\)' in the run, \{'frame_skip': 2\} now"):
        run_job(other_task, results, work)


def test_a_run_published_with_other_scoring_is_neither_skipped_nor_scored_again(tmp_path):
    """A job asking for more test episodes (or another selection) than its published run was
    scored with is refused, naming the setting, and the published files stay as they were."""
    job = tiny_job(agent_every=100)
    results, work = tmp_path / "results", tmp_path / "work"
    run_job(job, results, work)
    files = {p.name: p.read_bytes() for p in (results / job.name).iterdir()}
    for change, message in (({"episodes": 3}, "job.episodes: 2 in the run, 3 now"),
                            ({"selection_episodes": 7}, "job.selection_episodes: 50 in the run, 7 now"),
                            ({"agent_every": 150}, "job.agent_every: 100 in the run, 150 now")):
        with pytest.raises(SettingsChanged, match=re.escape(f"results/sac-empty-s0: {message}")):
            LocalRunner(workers=1).run([replace(job, **change)], results, work)
    assert {p.name: p.read_bytes() for p in (results / job.name).iterdir()} == files
    validation = tiny_job(stream="validation")  # no selection: only its episodes count
    run_job(validation, tmp_path / "v", work / "v")
    assert run_job(replace(validation, agent_every=150), tmp_path / "v", work / "v")["job"]["agent_every"] == validation.agent_every


def test_a_setting_added_after_a_run_reads_as_its_default_and_is_a_change_only_where_the_job_sets_another(tmp_path):
    """A run's config.json records the agent's settings of its day; one added since (with a
    default that keeps the agent as it was) is no change, unless the job asks for another value."""
    job = Job("ddqn", "dense", 0, 100)
    folder = tmp_path / job.name
    folder.mkdir()
    settings = job.settings()
    del settings["config"]["reward_scale"]  # a run from before the setting existed
    (folder / "config.json").write_text(json.dumps(settings))
    assert settings_changes(job, folder) == []
    assert settings_changes(replace(job, overrides={"reward_scale": 0.1}), folder) == [
        "config.reward_scale: '(unset)' in the run, 0.1 now"]
    settings["config"]["gamma"] = 0.99  # a recorded value that differs is a change
    (folder / "config.json").write_text(json.dumps(settings))
    assert settings_changes(job, folder) == ["config.gamma: 0.99 in the run, 0.95 now"]


def test_runs_in_progress_are_resumed_before_new_ones_start(tmp_path, capsys):
    from drlurban.experiments.jobs import split_published

    jobs = [tiny_job(seed=s) for s in range(4)]
    for seed, step in ((2, 150), (3, 300)):  # seeds 2 and 3 have a checkpoint
        (tmp_path / "work" / jobs[seed].name).mkdir(parents=True)
        (tmp_path / "work" / jobs[seed].name / "CHECKPOINT").write_text(f"step-{step:09d}-abc123\n")
    assert committed_step(tmp_path / "work" / jobs[3].name) == 300
    run_job(jobs[1], tmp_path / "results", tmp_path / "scratch")  # seed 1 is published
    done, todo = split_published(jobs, tmp_path / "results", tmp_path / "work")
    assert list(done) == [jobs[1].name] and [job.seed for job in todo] == [2, 3, 0]
    assert [job.seed for job in split_published(jobs, tmp_path / "results")[1]] == [0, 2, 3]  # no work folder: as given


def test_a_killed_local_run_is_reported_and_resumed_and_a_failing_one_tried_once_more(tmp_path, capfd):
    job, bad = tiny_job(), tiny_job(seed=1, overrides={"no_such_setting": 1})
    run_job(job, tmp_path / "uninterrupted", tmp_path / "work-uninterrupted")
    killer = KillAtFirstCheckpoint(job, tmp_path / "work")
    killer.start()
    outcomes = LocalRunner(workers=2).run([job, bad], tmp_path / "results", tmp_path / "work")
    killer.join()
    assert killer.killed is not None
    printed = capfd.readouterr().out  # the processes' lines too
    assert f"FAILED {job.name} (attempt 1 of 2; trying it once more): its process was killed (signal SIGKILL)" in printed
    assert f"{job.name}: resuming from the checkpoint at step 150" in printed
    assert_same_results(tmp_path / "uninterrupted" / job.name, tmp_path / "results" / job.name)
    failure = outcomes[bad.name]
    assert isinstance(failure, RunFailed) and failure.attempt == 2 and "no_such_setting" in failure.reason
    assert f"FAILED {bad.name} (attempt 2 of 2; giving up)" in printed and "Traceback" in printed
    assert not (tmp_path / "results" / bad.name).exists()


def test_a_terminated_sweep_stops_its_runs_and_publishes_nothing(tmp_path):
    job = tiny_job(steps=100_000)  # far longer than the test waits
    script = ("import sys; from pathlib import Path; from drlurban.experiments.local_runner import LocalRunner; "
              "from sweeps import tiny_job; LocalRunner(1).run([tiny_job(steps=100_000)], Path(sys.argv[1]), Path(sys.argv[2]))")
    root = Path(__file__).resolve().parent.parent
    sweep = subprocess.Popen([sys.executable, "-c", script, str(tmp_path / "results"), str(tmp_path / "work")], cwd=root,
                             env={**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(root / "tests")])})
    run_dir, log = tmp_path / "work" / job.name, log_path(job, tmp_path / "work")
    deadline = time.monotonic() + 120
    while not committed_step(run_dir) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert committed_step(run_dir), "the run committed no checkpoint"
    run_pid = int(re.search(r"\(pid (\d+)\)", log.read_text()).group(1))
    sweep.terminate()
    assert sweep.wait(timeout=30) != 0
    deadline = time.monotonic() + 10
    while _alive(run_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(run_pid), "the run's process outlived the terminated sweep"
    assert not (tmp_path / "results" / job.name).exists()  # nothing half-published


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = Path(f"/proc/{pid}/stat")
    return not (state.is_file() and state.read_text().split(")")[-1].split()[0] == "Z")  # a zombie has ended


def test_the_ray_backend_without_ray_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(SystemExit, match=r"pip install -e '\.\[ray\]'"):
        make_runner("ray")
    with pytest.raises(SystemExit, match="pip install"):
        main(["reproduce", "--backend", "ray", "--quick"])
    with pytest.raises(SystemExit, match="--address is for --backend ray"):
        main(["ablate", "--address", "localhost:6379"])
