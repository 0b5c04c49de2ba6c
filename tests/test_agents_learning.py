"""Learning checks in the style of Stable-Baselines3's identity tests: every agent must solve
a tiny task within a small budget (seconds on one CPU thread)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from agent_envs import BrightnessImage, Reach1D
from drlurban.agents import SAC, SAC2019, TD3, load, run_episodes, summarize, train

torch.set_num_threads(1)


class StandStill:
    """A policy that never moves, for the baseline return."""

    def act(self, obs, deterministic=True):
        return np.zeros(1, np.float32)


def eval_return(agent, env_fn, episodes=40):
    return summarize(run_episodes(agent, env_fn(), seed=123, episodes=episodes))["return_mean"]


def test_reach1d_baseline():
    # standing still scores about -8 * E|x - g| = -5.3; the checks below ask for better than -1.5
    assert eval_return(StandStill(), Reach1D, 200) == pytest.approx(-16 / 3, abs=0.4)


@pytest.mark.parametrize(
    "algo, config, Agent",
    [
        ("sac", {"variant": "2018"}, SAC),
        ("sac", {"variant": "2019"}, SAC2019),
        # the paper's noise schedule, on a time scale fitting the budget
        ("td3", {"delta": (0.5,), "decay_steps": 2000, "max_episode_steps": 8}, TD3),
    ],
    ids=["sac2018", "sac2019", "td3"],
)
def test_continuous_agents_reach_the_target(algo, config, Agent, tmp_path):
    cfg = {"learning_starts": 200, "batch_size": 64, **config}
    run = train(algo, Reach1D, steps=1000, seed=0, run_dir=tmp_path, config=cfg, eval_every=1000, eval_steps=80, progress=False)
    agent = load(run)
    assert type(agent) is Agent
    assert eval_return(agent, Reach1D) > -1.5


def test_ddqn_reaches_the_target(tmp_path):
    make = lambda: Reach1D(discrete=True)  # noqa: E731
    cfg = {"learning_starts": 200, "batch_size": 64, "epsilon_decay_steps": 1000}
    run = train("ddqn", make, steps=1500, seed=0, run_dir=tmp_path, config=cfg, eval_every=1500, eval_steps=80, progress=False)
    assert eval_return(load(run), make) > -2.0


def test_ddpg_reads_the_image(tmp_path):
    # Lillicrap's settings except: a batch of 32, 100 uniformly random first actions, and no L2
    # decay on the critic (1e-2 drowns the action signal of rewards in [-2, 0] within the budget)
    cfg = {"batch_size": 32, "learning_starts": 100, "critic_weight_decay": 0.0}
    run = train("ddpg", BrightnessImage, steps=600, seed=0, run_dir=tmp_path, config=cfg, eval_every=600, eval_steps=20, progress=False)
    assert eval_return(load(run), BrightnessImage, 100) > -0.15  # ignoring the image: -0.5 at best
