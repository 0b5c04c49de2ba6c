"""The ablations: their switches, their plan and their summary."""

import json

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import drlurban  # noqa: F401  (registers the env)
from drlurban.experiments.ablations import (COMPARISONS, RESULTS, VARIANTS, choose, format_summary, missing_inputs, plan,
                                           study_scenario, summary_table, variant_key)
from drlurban.task.reward import default_reward_config, reward_terms
from drlurban.task.vocabulary import CHECKPOINTS
from drlurban.vae.model import DEFAULT_WEIGHTS, resolve_weights


def test_without_the_speed_fold_r_v_is_the_speed():
    folded, plain = default_reward_config(), {**default_reward_config(), "speed_limit": None}
    assert reward_terms(7.0, 0.0, False, 0.0, folded)["r_v"] == 3.0  # 10 - 7
    assert reward_terms(7.0, 0.0, False, 0.0, plain)["r_v"] == 7.0
    assert reward_terms(4.0, 0.0, False, 0.0, plain)["r_v"] == reward_terms(4.0, 0.0, False, 0.0, folded)["r_v"] == 4.0


@pytest.mark.parametrize("limit", [0, -5.0, "5", True])
def test_a_bad_speed_limit_is_refused(limit):
    with pytest.raises(ValueError, match=r"speed_limit .*None.*got"):
        gym.make("drlurban/Roundabout-v0", config={"reward": {"speed_limit": limit}})


def test_each_comparison_runs_its_variants_with_the_same_budget_and_seeds():
    jobs = plan(steps=20_000, seeds=3)
    names = [job.name for job in jobs]
    assert len(names) == len(set(names)) == 3 * len(VARIANTS)
    for comparison, (_, variants) in COMPARISONS.items():
        chosen = plan(steps=20_000, seeds=3, only=comparison)
        assert sorted({variant_key(j.algo, j.scenario, j.variant) for j in chosen}) == sorted(variants)
        assert {j.steps for j in chosen} == {20_000} and {j.seed for j in chosen} == {0, 1, 2}
        assert len({j.scenario for j in chosen}) == 1 and {j.obs for j in chosen} == {"latent"}
    k1 = next(j for j in jobs if j.name == "sac-dense-k1-s0")
    assert k1.env_config == {"frame_skip": 1, "max_steps": 2000}  # the episode keeps its 200 s (2000 x 1 tick x 0.1 s)
    assert next(j for j in jobs if j.name == "ddqn-dense-uniform-s1").overrides == {"exploration": "uniform"}


def test_the_perception_comparison_trains_sac_for_200k_decisions_on_the_paper_budget_vaes():
    jobs = plan(only="perception")
    assert sorted({j.variant for j in jobs}) == ["vae_paper", "vae_paper_motion", "vae_paper_velocity"]
    assert {j.algo for j in jobs} == {"sac"} and {j.steps for j in jobs} == {200_000}
    assert {j.stream for j in jobs} == {"validation"} and {j.seed for j in jobs} == {0, 1, 2}
    assert {j.steps for j in plan(steps=1000, only="perception")} == {1000}  # --steps overrides every budget
    assert {j.steps for j in plan(only="frame_skip")} == {20_000}
    vaes = {j.variant: j.env_config["observation_config"]["vae"] for j in jobs}
    assert vaes == {"vae_paper": "data/vae-paper/vae.pt", "vae_paper_motion": "data/vae-paper/vae.pt",
                    "vae_paper_velocity": "data/vae-velocity-paper/vae.pt"}


@pytest.mark.parametrize("name, size", [("sac-vae_paper", 64), ("sac-vae_paper_velocity", 64),
                                        ("sac-vae_paper_motion", 64 + 2 + 64)])
def test_the_perception_variants_make_their_env(name, size):
    """With the shipped VAE standing in for the paper-budget one (same architecture)."""
    config = json.loads(json.dumps(VARIANTS[name].env_config))
    config["observation_config"]["vae"] = "data/vae/vae.pt"
    env = gym.make("drlurban/Roundabout-v0", observation="latent", config=config)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (size,)
    horizon = config["observation_config"].get("birdview", {}).get("velocity_horizon")
    assert horizon == (1.0 if "velocity" in name else None)


def test_unknown_ablation_names_are_refused_with_the_accepted_ones():
    with pytest.raises(ValueError, match=r"unknown ablation\(s\) \['frameskip'\].*'frame_skip'"):
        plan(only="frameskip")


def test_the_velocity_variant_needs_its_own_vae():
    velocity = plan(only="sac-velocity")
    assert missing_inputs(velocity) == ([] if resolve_weights("data/vae-velocity/vae.pt").is_file()
                                        else ["data/vae-velocity/vae.pt"])
    assert missing_inputs(plan(only="frame_skip")) == []


def test_shipped_weights_are_found_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_weights("data/vae/vae.pt") == DEFAULT_WEIGHTS
    assert resolve_weights("elsewhere/vae.pt").as_posix() == "elsewhere/vae.pt"


@pytest.mark.parametrize("name", [n for n, v in VARIANTS.items() if v.needs is None])
def test_every_variant_makes_its_env(name):
    variant = VARIANTS[name]
    env = gym.make("drlurban/Roundabout-v0", observation="latent", config=variant.env_config or {},
                   action_type="discrete" if variant.algo == "ddqn" else "continuous")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (64,)
    for key, value in (variant.env_config or {}).items():
        if not isinstance(value, dict):
            assert env.unwrapped.config[key] == value


def fake_run(folder, algo, variant, seed, checkpoints, collisions, stream=None):
    run = folder / f"{algo}-dense-{variant}-s{seed}"
    run.mkdir()
    pd.DataFrame({"checkpoint": checkpoints}).to_csv(run / "episodes.csv", index=False)
    summary = {"job": {"algo": algo, "scenario": "dense", "seed": seed, "steps": 20_000, "variant": variant},
               "return_mean": 100.0 * seed, "terminations": {"goal": int(np.sum(np.array(checkpoints) == 5)), "collision": sum(collisions.values())},
               "collision_kinds": collisions} | ({} if stream is None else {"stream": stream})
    (run / "summary.json").write_text(json.dumps(summary))
    pd.DataFrame({"step": [10_000, 20_000], "wall_time": [300.0, 600.0 + 60 * seed]}).to_csv(run / "progress.csv", index=False)


def test_summary_pairs_each_variant_with_the_paper_setting(tmp_path):
    fake_run(tmp_path, "sac", "base", 0, [5] * 3 + [1] * 7, {"rear_end": 4, "side": 3})
    fake_run(tmp_path, "sac", "base", 1, [5] * 5 + [1] * 5, {"rear_end": 2, "side": 3})
    fake_run(tmp_path, "sac", "k10", 0, [1] * 10, {"side": 10})
    table = summary_table(tmp_path)
    base = table[(table.comparison == "frame_skip") & (table.variant == "sac-base")].iloc[0]
    assert base.paper_setting and base.seeds == 2 and base.episodes == 20
    assert base.goal == pytest.approx(0.4) and base.entrance == 1.0
    assert base.rear_end == 6 and base.rear_end_per_episode == pytest.approx(0.3)
    k10 = table[table.variant == "sac-k10"].iloc[0]
    assert k10.goal == 0.0 and k10.goal_high == pytest.approx(0.2775, abs=1e-3)  # one seed: Wilson
    assert set(table.comparison) == {"frame_skip"}  # the only one with two variants finished
    assert base.train_minutes == [10.0, 11.0] and k10.train_minutes == [10.0]  # the last wall_time of each run
    text = format_summary(table)
    assert "| 0 | 10 to 11 |" in text and "| 0 | 10 |" in text  # the time-limit column, then the training minutes
    assert "### frame_skip" in text and "| sac-base (paper) | 2 | 20,000 | 100% [100%, 100%]" in text
    header, rule = text.splitlines()[2:4]
    assert header.count("|") == rule.count("|")  # a well-formed markdown table


def test_the_ablations_are_scored_on_validation_and_compared_on_one_stream_only(tmp_path):
    assert {job.stream for job in plan()} == {"validation"}
    fake_run(tmp_path, "sac", "base", 0, [5] * 3 + [1] * 7, {"side": 1})  # names no stream: scored on test
    fake_run(tmp_path, "sac", "k10", 0, [1] * 10, {"side": 10}, stream="validation")
    assert summary_table(tmp_path).empty  # one variant on each stream: nothing to compare
    fake_run(tmp_path, "sac", "k1", 0, [2] * 10, {}, stream="validation")
    table = summary_table(tmp_path)
    assert list(table.variant) == ["sac-k1", "sac-k10"] and set(table.stream) == {"validation"}
    fake_run(tmp_path, "sac", "k1", 1, [2] * 10, {}, stream="validation")
    fake_run(tmp_path, "sac", "k10", 1, [0, 1] * 5, {}, stream="test")
    table = summary_table(tmp_path).set_index(["stream", "variant"])
    assert table.loc[("validation", "sac-k1"), "seeds"] == 2 and table.loc[("validation", "sac-k10"), "seeds"] == 1
    assert table.loc[("test", "sac-base"), "seeds"] == 1 and table.loc[("test", "sac-k10"), "entrance"] == 0.5
    assert "(validation episodes)" in format_summary(table.reset_index()) and "(test episodes: " in format_summary(table.reset_index())


def test_ddqn_empty_study_varies_one_setting_each_on_the_empty_roundabout():
    jobs = plan(only="ddqn_empty")
    assert {j.scenario for j in jobs} == {"empty"} and {j.algo for j in jobs} == {"ddqn"}
    assert {j.steps for j in jobs} == {100_000} and {j.stream for j in jobs} == {"validation"}
    by_variant = {j.variant: j for j in jobs if j.seed == 0}
    assert by_variant["base"].name == "ddqn-empty-base-s0"
    latent = {"observation_config": {"vae": "data/vae-paper/vae.pt"}}
    assert by_variant["base"].overrides == {} and by_variant["base"].env_config == latent
    assert by_variant["steer7"].env_config == {**latent, "discrete_steering": [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3]}
    assert {by_variant[v].env_config["observation_config"]["vae"] for v in by_variant} == {"data/vae-paper/vae.pt"}
    assert by_variant["kappa02"].overrides == {"temperature": 0.2}
    assert by_variant["scale01"].overrides == {"reward_scale": 0.1}
    assert by_variant["eps30k"].overrides == {"epsilon_decay_steps": 30_000}
    env = gym.make("drlurban/Roundabout-v0", scenario="empty", action_type="discrete", observation="kinematic",
                   config={"discrete_steering": by_variant["steer7"].env_config["discrete_steering"]})
    assert env.action_space.n == 21 and (0.0, 0.2) in env.unwrapped.discrete_actions


def test_choose_keeps_the_best_goal_share_on_validation_ties_going_back_through_the_checkpoints(tmp_path):

    variants = COMPARISONS["ddqn_empty"][1]
    for i, name in enumerate(variants):
        algo, scenario, variant = name.split("-")
        for seed in range(3):  # base and steer7 tie at the goal; steer7 is ahead at the desired exit
            checkpoints = {"base": [5] * 5 + [3] * 5, "steer7": [5] * 5 + [4] * 5}.get(variant, [2] * 10)
            fake_run(tmp_path, algo, variant, seed, checkpoints, {}, stream="validation")
            summary = json.loads((tmp_path / f"ddqn-dense-{variant}-s{seed}" / "summary.json").read_text())
            summary["job"]["scenario"] = scenario
            summary["job"]["steps"] = VARIANTS[name].steps  # the study's budget: its runs count as its seeds
            (tmp_path / f"ddqn-dense-{variant}-s{seed}" / "summary.json").write_text(json.dumps(summary))
    table = summary_table(tmp_path)
    assert choose(table, "ddqn_empty") == "ddqn-empty-steer7"
    assert choose(table, "ddqn_empty", seeds=4) is None  # not every seed has finished
    assert choose(table[table.variant != "ddqn-empty-eps30k"], "ddqn_empty") is None
    test_only = table.assign(stream="test")
    assert choose(test_only, "ddqn_empty") is None  # never chosen on the test stream
    with pytest.raises(ValueError, match="unknown comparison 'ddqn'.*'ddqn_empty'"):
        choose(table, "ddqn")


def test_choose_ties_shares_that_differ_in_their_last_bit_and_breaks_ties_by_the_rule():

    def row(variant, goal, desired_exit=0.5):
        shares = {name: 0.9 for name in CHECKPOINTS} | {"desired_exit": desired_exit, "goal": goal}
        return {"comparison": "frame_skip", "stream": "validation", "variant": variant, "seeds": 3, "steps": [20_000],
                **shares}

    a, b = np.mean([0.8, 0.7, 0.9]), np.mean([0.8, 0.9, 0.7])  # one share, its seeds in two orders
    assert a != b
    low, high = sorted((a, b))
    table = pd.DataFrame([row("sac-base", low, desired_exit=0.85), row("sac-k1", high), row("sac-k10", 0.1)])
    assert choose(table, "frame_skip") == "sac-base"  # tied at the goal, ahead at the desired exit
    tied = pd.DataFrame([row("sac-base", 0.5), row("sac-k1", 0.5), row("sac-k10", 0.5)])
    assert choose(tied, "frame_skip") == "sac-base"  # tied everywhere: the paper's setting
    assert choose(tied.assign(goal=[0.4, 0.5, 0.5]), "frame_skip") == "sac-k1"  # then the variant listed first
    longer = tied.assign(steps=[[20_000], [20_000, 100_000], [20_000]])  # a seed of another budget among k1's
    assert choose(longer, "frame_skip") is None


def test_the_written_summary_states_its_findings_from_its_own_table(tmp_path):
    from drlurban.experiments.ablations import write_summary

    fake_run(tmp_path, "sac", "base", 0, [5] * 3 + [1] * 7, {"rear_end": 4, "side": 3}, stream="validation")
    fake_run(tmp_path, "sac", "k10", 0, [1] * 10, {"side": 10}, stream="validation")
    write_summary(tmp_path)
    text = (tmp_path / "summary.md").read_text()
    assert "## Findings" in text and "validation stream (where choices are made): frame_skip" in text
    assert "frame_skip, validation stream: sac-k10 against sac-base (the paper's setting)" in text
    assert "goal         0 % [0 %, 28 %] against 30 % [11 %, 60 %]: sac-base ahead, the intervals overlap" in text
    assert "10 of 10 episodes (0 rear-end) against 7 of 10 (4 rear-end)" in text
    assert pd.read_csv(tmp_path / "summary.csv").shape[0] == 2


def test_the_written_summary_names_each_choice_with_the_goal_share_of_every_seed(tmp_path):
    from drlurban.experiments.ablations import write_summary

    for seed, goals in enumerate((3, 10, 0)):  # seed 2 of base never reaches the goal
        fake_run(tmp_path, "sac", "base", seed, [5] * goals + [1] * (10 - goals), {}, stream="validation")
    fake_run(tmp_path, "sac", "k10", 1, [5] * 10, {}, stream="validation")
    fake_run(tmp_path, "sac", "k10", 0, [5] * 5 + [2] * 5, {}, stream="validation")
    write_summary(tmp_path)
    text = (tmp_path / "summary.md").read_text()
    choices = text[text.index("## Choices"):text.index("## Findings")]
    assert "- **frame_skip** no choice yet: sac-k1, sac-k10 lack finished seeds at their budget" in choices
    assert "  - sac-base: s0 30%, s1 100%, s2 0%" in choices and "  - sac-k10: s0 50%, s1 100%" in choices
    for seed in range(2, 3):
        fake_run(tmp_path, "sac", "k10", seed, [1] * 10, {}, stream="validation")
    for seed in range(3):
        fake_run(tmp_path, "sac", "k1", seed, [1] * 10, {}, stream="validation")
    write_summary(tmp_path)
    text = (tmp_path / "summary.md").read_text()
    assert "- **frame_skip** keeps **sac-k10**. Goal share by seed:" in text  # 50 % against base's 43 %
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("variant")
    assert summary.loc["sac-base", "seed_list"] == "0;1;2" and summary.loc["sac-base", "seed_goal"] == "0.3000;1.0000;0.0000"


def test_ddqn_dense_study_runs_on_dense_traffic_and_the_paper_budget_vae():
    jobs = plan(only="ddqn_dense")
    variants = ("vae_paper", "vae_paper_kappa02", "vae_paper_kappa02_gamma099")
    assert [j.name for j in jobs] == [f"ddqn-dense-{v}-s{s}" for v in variants for s in range(3)]
    assert {j.steps for j in jobs} == {200_000} and {j.stream for j in jobs} == {"validation"}
    by_variant = {j.variant: j for j in jobs if j.seed == 0}
    latent = {"observation_config": {"vae": "data/vae-paper/vae.pt"}}
    assert all(by_variant[v].env_config == latent for v in variants)
    assert [by_variant[v].overrides for v in variants] == [{}, {"temperature": 0.2}, {"temperature": 0.2, "gamma": 0.99}]
    assert study_scenario("ddqn_dense") == "dense" and study_scenario("ddqn_empty") == "empty"
    with pytest.raises(ValueError, match="unknown comparison 'ddqn'"):
        study_scenario("ddqn")
    from drlurban.agents.ddqn import DDQNConfig

    assert DDQNConfig().gamma == 0.95 and DDQNConfig().temperature == 1.0  # the paper-faithful variant: the defaults


def test_ddqn_dense_builds_on_the_empty_study_s_choice():
    """The dense study's candidates carry what `ddqn_empty` kept on the validation stream, so the
    plan's DDQN runs on dense traffic run a combination scored there."""
    kept = choose(summary_table(RESULTS), "ddqn_empty")
    assert kept == "ddqn-empty-kappa02"
    empty = VARIANTS[kept]
    for name in ("ddqn-vae_paper_kappa02", "ddqn-vae_paper_kappa02_gamma099"):
        dense = VARIANTS[name]
        assert {k: dense.agent_config[k] for k in empty.agent_config} == empty.agent_config
        assert {k: v for k, v in dense.env_config.items() if k != "observation_config"} == \
            {k: v for k, v in empty.env_config.items() if k != "observation_config"}
