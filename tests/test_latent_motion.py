"""The latent state's motion entries (observation_config "motion", beyond the paper).

Off by default: the latent observation stays the paper's 64 floats, the same arrays as
before. Switched on, it appends the ego's speed / 10 m/s, its current steering / 0.3 rad and
the latent's change since the previous decision, in that order.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import drlurban  # noqa: F401  (registers the env)
from drlurban.__main__ import main
from drlurban.vae.latent import MOTION
from drlurban.vae.model import DEFAULT_WEIGHTS, Encoder, load_weights

ALL = ["speed", "steering", "latent_change"]
ACTIONS = [(1.0, 0.5), (1.0, -1.0), (-0.5, 0.0), (0.3, 0.2), (0.0, -0.4)]


def make(scenario="dense", **observation_config):
    config = {"observation_config": observation_config} if observation_config else None
    return gym.make("drlurban/Roundabout-v0", scenario=scenario, observation="latent", config=config)


def episode(env, seed=3):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for action in ACTIONS:
        obs, *_ = env.step(np.asarray(action, dtype=np.float32))
        out.append(obs)
    return np.stack(out)


def test_off_by_default_the_paper_state_is_unchanged():
    default, empty, motion = make(), make(motion=[]), make(motion=ALL)
    assert default.observation_space.shape == empty.observation_space.shape == (64,)
    assert motion.observation_space.shape == (64 + 1 + 1 + 64,)
    assert motion.observation_space.dtype == np.float32
    a, b, c = episode(default), episode(empty), episode(motion)
    assert a.shape == (len(ACTIONS) + 1, 64) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c[:, :64])  # the latent part is the same with the entries on
    # the default is still the frozen encoding of the bird-view alone
    image = default.unwrapped.observation.image
    np.testing.assert_array_equal(a[-1], Encoder(load_weights(DEFAULT_WEIGHTS)).encode(image)[0])


def test_speed_and_steering_after_known_actions_on_the_empty_roundabout():
    env = make("empty", motion=["speed", "steering"])
    assert env.observation_space.shape == (66,)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and tuple(obs[64:]) == (0.0, 0.0)  # at rest, wheels straight
    ego = env.unwrapped.ego
    # 4 ticks of 0.1 s a decision: acceleration 3 a_0 m/s^2, steering 0.3 a_1 rad
    expected = [(1.2, 0.5), (2.4, -1.0), (1.8, 0.0), (2.16, 0.2), (2.16, -0.4)]
    for action, (speed, steering) in zip(ACTIONS, expected):
        obs, *_ = env.step(np.asarray(action, dtype=np.float32))
        np.testing.assert_allclose(obs[64:], [speed / 10, steering], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs[64:], [ego.speed / 10, ego.action["steering"] / 0.3], rtol=1e-6)


def test_the_latent_change_is_zero_at_reset_then_the_difference():
    env = make(motion=ALL)
    obs = episode(env)
    latent, change = obs[:, :64], obs[:, 66:]
    assert change.shape == latent.shape
    np.testing.assert_array_equal(change[0], np.zeros(64, dtype=np.float32))
    np.testing.assert_array_equal(change[1:], latent[1:] - latent[:-1])
    assert np.abs(change[1:]).max() > 0
    again, _ = env.reset(seed=5)  # reset forgets the last episode's latent
    np.testing.assert_array_equal(again[66:], np.zeros(64, dtype=np.float32))
    np.testing.assert_array_equal(again[64:66], [0.0, 0.0])


def test_the_entries_follow_in_a_fixed_order_whatever_the_lists():
    assert MOTION == tuple(ALL)
    a = episode(make(motion=["latent_change", "speed"]))
    b = episode(make(motion=ALL))
    assert a.shape[1] == 64 + 1 + 64
    np.testing.assert_array_equal(a[:, :65], b[:, :65])
    np.testing.assert_array_equal(a[:, 65:], b[:, 66:])
    assert episode(make(motion=("steering",))).shape[1] == 65  # a tuple too


@pytest.mark.parametrize("value", ["speed", ["velocity"], ["speed", "speed"], [1], [True], None, True,
                                   {"speed": True}, ["speed", ["steering"]], ("Speed",)])
def test_bad_motion_values_are_refused_by_name(value):
    with pytest.raises(ValueError) as error:
        make(motion=value)
    message = str(error.value)
    assert "observation_config.motion" in message and repr(value) in message
    assert str(list(MOTION)) in message


def test_an_unknown_key_names_motion_among_the_accepted():
    with pytest.raises(ValueError, match=r"unknown latent observation_config key 'motions'; accepted: .*'motion'"):
        make(motions=ALL)


def test_the_command_line_switches_it_on(tmp_path, capsys):
    run = tmp_path / "run"
    main(["train", "--algo", "sac", "--observation", "latent", "--scenario", "empty", "--steps", "40",
          "--no-progress", "--run-dir", str(run), "--set", "learning_starts=20", "--set", "batch_size=8",
          "--env", 'observation_config.motion=["speed","steering","latent_change"]'])
    kwargs = json.loads((run / "config.json").read_text())["env_kwargs"]
    assert kwargs["config"]["observation_config"]["motion"] == ALL
    main(["evaluate", str(run), "--episodes", "1", "--json", str(tmp_path / "summary.json")])
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 1
