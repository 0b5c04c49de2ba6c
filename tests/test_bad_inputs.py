"""Bad values are refused where they enter, with the setting's name in the message.

Three tables of bad inputs, as a hostile but realistic user gives them: the env's settings
(`RoundaboutTask(config=...)`, dotted keys for nested ones), the agents' configs
(`make_config`) and the command line (`python -m drlurban ...`, which prints one line
`drlurban: error: ...` and exits with status 2). Each case must be refused with the setting's
name (and, for the env and the agents, the bad value) in the message; a few edge values
beside them must be accepted. Every setting has a rule: a new setting without one fails here.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from drlurban.__main__ import main
from drlurban.agents.algorithms import ALGOS, CONFIG_RULES, make_config, rule_for
from drlurban.sim import scene
from drlurban.sim.checks import finite_non_negative_float, finite_positive_float, non_negative_int, positive_int
from drlurban.task.env import RoundaboutTask, config_rules, default_config
from drlurban.task.reward import REWARD_RULES, default_reward_config
from drlurban.vae import dataset

nan, inf = float("nan"), float("inf")


def nested(key: str, value) -> dict:
    """"reward.speed_limit", 5 -> {"reward": {"speed_limit": 5}}"""
    *parents, leaf = key.split(".")
    out = node = {}
    for name in parents:
        node = node.setdefault(name, {})
    node[leaf] = value
    return out


# -- the env's settings -------------------------------------------------------------------------
ENV_BAD = [
    ("reward.speed_limit", nan), ("reward.speed_limit", inf), ("reward.speed_limit", -1.0), ("reward.speed_limit", 0),
    ("reward.speed_limit", "5"), ("reward.speed_limit", True),
    ("reward.collision", nan), ("reward.collision", "x"), ("reward.off_route", inf),
    ("reward.off_route_distance", 0.0), ("reward.off_route_distance", nan),
    ("reward.off_route_shape", "cubic"), ("reward.steering_weight", nan), ("reward.steering_weight", -0.5),
    ("reward.constant", nan), ("reward", 5),
    ("fast_sim", "no"), ("fast_sim", 1), ("fast_sim", None),
    ("simulation_frequency", -10), ("simulation_frequency", 0), ("simulation_frequency", nan),
    ("simulation_frequency", True), ("simulation_frequency", 1e6),
    ("frame_skip", True), ("frame_skip", 0), ("frame_skip", 2.0), ("frame_skip", "4"),
    ("max_steps", 0), ("max_steps", 1.5), ("max_steps", True),
    ("start_longitudinal", 1e9), ("start_longitudinal", -5.0), ("start_longitudinal", nan), ("start_longitudinal", "110"),
    ("initial_speed", -1.0), ("initial_speed", nan), ("initial_speed", 100.0),
    ("goal_distance", -10.0), ("goal_distance", nan), ("goal_distance", 1e6),
    ("checkpoint_tolerance", 0.0), ("checkpoint_tolerance", -1), ("checkpoint_tolerance", nan),
    ("route_deviation_limit", -1.0), ("route_deviation_limit", 0.0), ("route_deviation_limit", nan),
    ("route_deviation_limit", "8"),
    ("discrete_acceleration", ()), ("discrete_acceleration", (5.0,)), ("discrete_acceleration", (0.0, 0.0)),
    ("discrete_acceleration", "abc"), ("discrete_steering", (nan,)), ("discrete_steering", (0.0, True)),
    ("scenario", "busy"), ("action_type", "hybrid"), ("observation", "lidar"), ("observation", 3),
    ("traffic", "dense"), ("traffic", None),
    ("traffic.spawn_rate", -0.1), ("traffic.spawn_rate", nan), ("traffic.spawn_rate", inf),
    ("traffic.initial_vehicles", -1), ("traffic.initial_vehicles", 2.5), ("traffic.initial_vehicles", True),
    ("traffic.initial_vehicles", 10**9),
    ("traffic.speed_range", (8.0, 5.0)), ("traffic.speed_range", (-1.0, 5.0)), ("traffic.speed_range", "fast"),
    ("traffic.speed_range", (5.0,)), ("traffic.speed_range", (5.0, nan)),
    ("traffic.spawn_distance", 1e9), ("traffic.spawn_distance", nan), ("traffic.spawn_distance", 10.0),
    ("traffic.clearance", -1.0), ("traffic.ego_clearance", nan), ("traffic.placement_radius", 0.0),
    ("traffic.despawn_distance", -1.0), ("traffic.despawn_distance", 80.0),
    ("traffic.deadlock_time", 0.0), ("traffic.deadlock_time", nan),
    ("traffic.nosuch", 1), ("observation_config", 5), ("frameskip", 4), ("reward.speed", 5),
]


#: unknown keys: the message names the key and the accepted ones (not a value)
UNKNOWN = {"traffic.nosuch": "unknown traffic key 'nosuch'", "frameskip": "unknown config key 'frameskip'",
           "reward.speed": "unknown config key 'reward.speed'"}


@pytest.mark.parametrize("key, value", ENV_BAD, ids=[f"{k}={v!r}" for k, v in ENV_BAD])
def test_the_env_refuses_a_bad_setting_by_its_name(key, value):
    with pytest.raises(ValueError) as error:
        RoundaboutTask(scenario=None if key == "scenario" else "empty", config=nested(key, value))
    message = str(error.value)
    if key in UNKNOWN:
        assert message.startswith(UNKNOWN[key]) and "accepted: [" in message
    else:
        assert key in message and repr(value) in message


ENV_VALID = [
    ("reward.speed_limit", None), ("reward.speed_limit", 1e-3), ("route_deviation_limit", None),
    ("reward.steering_weight", 0.0), ("reward.collision", 0), ("frame_skip", 1), ("frame_skip", np.int64(4)),
    ("simulation_frequency", 20), ("simulation_frequency", 10.0), ("start_longitudinal", 0), ("start_longitudinal", 127.5),
    ("initial_speed", 0.0), ("initial_speed", 20.0), ("goal_distance", 42.5), ("goal_distance", 170.0),
    ("discrete_steering", (-0.3, -0.15, 0, 0.15, 0.3)), ("discrete_steering", [0.3]), ("fast_sim", False),
    ("fast_sim", np.True_), ("reward.off_route_shape", "quadratic"), ("observation_config", None),
    ("traffic.spawn_rate", 0.0), ("traffic.initial_vehicles", 0), ("traffic.speed_range", [6.0, 6.0]),
    ("traffic.clearance", 0.0), ("traffic.spawn_distance", 42.6), ("traffic.spawn_distance", 94.9),
]


@pytest.mark.parametrize("key, value", ENV_VALID, ids=[f"{k}={v!r}" for k, v in ENV_VALID])
def test_the_env_accepts_edge_values(key, value):
    env = RoundaboutTask(scenario="dense" if key.startswith("traffic") else "empty", config=nested(key, value))
    env.reset(seed=0)
    for _ in range(3):
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample() * 0)
        assert math.isfinite(reward)
        if terminated or truncated:
            break


#: the latent observation's own settings (drlurban/vae/latent.py): "motion" is a list of names
LATENT_BAD = [("observation_config.motion", "speed"), ("observation_config.motion", ["velocity"]),
              ("observation_config.motion", ["speed", "speed"]), ("observation_config.motion", [0]),
              ("observation_config.motion", None)]


@pytest.mark.parametrize("key, value", LATENT_BAD, ids=[f"latent {k}={v!r}" for k, v in LATENT_BAD])
def test_the_latent_observation_refuses_a_bad_setting_by_its_name(key, value):
    with pytest.raises(ValueError) as error:
        RoundaboutTask(scenario="empty", observation="latent", config=nested(key, value))
    message = str(error.value)
    assert key in message and repr(value) in message
    assert "['speed', 'steering', 'latent_change']" in message


def test_every_env_setting_has_a_rule():
    assert set(config_rules()) == set(default_config())
    assert set(REWARD_RULES) == set(default_reward_config())
    assert set(scene.traffic_rules()) == {f.name for f in dataclasses.fields(scene.TrafficConfig)}
    RoundaboutTask()  # the defaults pass their rules


def test_the_start_and_goal_ranges_are_the_lanes_they_lie_on():
    """start_longitudinal runs along the south approach's straight lane and goal_distance
    along the west exit's straight road (to 0.1 m): the bounds of the messages."""
    network = scene.build_network()
    start = network.get_lane(scene.ENTRIES["south"][0])
    assert config_rules()["start_longitudinal"].accepted.startswith(f"a finite number in [0, {start.length}]")
    assert config_rules()["goal_distance"].accepted.startswith("a finite number in [42.5, 170.0]")


# -- the agents' configs ------------------------------------------------------------------------
AGENT_BAD = [
    ("ddqn", "gamma", 5), ("ddqn", "gamma", nan), ("ddqn", "gamma", -0.1), ("sac", "tau", 0.0), ("sac", "tau", 1.5),
    ("td3", "policy_lr", -1.0), ("td3", "q_lr", nan), ("ddqn", "learning_rate", 0.0), ("ddpg", "actor_lr", inf),
    ("ddqn", "buffer_size", 0), ("ddqn", "batch_size", 0), ("sac", "buffer_size", 100), ("ddpg", "batch_size", True),
    ("sac", "hidden_sizes", (0,)), ("sac", "hidden_sizes", ()), ("sac", "hidden_sizes", "256"), ("ddqn", "hidden_sizes", 64),
    ("ddqn", "learning_starts", -1), ("ddqn", "exploration", "boltzmann"), ("ddqn", "loss", "l1"),
    ("ddqn", "max_grad_norm", 0.0), ("ddqn", "max_grad_norm", nan), ("ddqn", "dueling", "true"), ("ddqn", "n_step", 0),
    ("ddqn", "n_step", 2.0), ("ddqn", "epsilon_start", 1.5), ("ddqn", "epsilon_end", -0.1), ("ddqn", "temperature", 0.0),
    ("ddqn", "target_update_interval", 0), ("ddqn", "epsilon_decay_steps", -1),
    ("td3", "delta", (-0.1, 0.1)), ("td3", "delta", ()), ("td3", "policy_delay", 0), ("td3", "target_policy_noise", -1.0),
    ("td3", "target_noise_clip", nan), ("td3", "exploration", "x"), ("td3", "exploration", "q_weighted"),
    ("td3", "max_episode_steps", 0), ("td3", "decay_steps", 0), ("td3", "negative_slope", nan),
    ("td3", "policy_hidden", (64, -1)), ("td3", "q_hidden", (64.0,)), ("td3", "gaussian_sigma", -0.1),
    ("sac", "variant", "2020"), ("sac", "variant", True), ("sac", "alpha", 0.0), ("sac", "alpha", nan),
    ("sac", "log_std_min", 5.0), ("sac", "log_std_max", nan), ("sac", "target_entropy", nan),
    ("ddpg", "conv_channels", ()), ("ddpg", "kernel_size", 0), ("ddpg", "stride", 1.5), ("ddpg", "hidden_sizes", (200,)),
    ("ddpg", "critic_weight_decay", -1.0), ("ddpg", "ou_sigma", nan), ("ddpg", "ou_theta", -1.0), ("ddpg", "final_init", 0.0),
]


@pytest.mark.parametrize("algo, field, value", AGENT_BAD, ids=[f"{a}.{f}={v!r}" for a, f, v in AGENT_BAD])
def test_an_agent_config_refuses_a_bad_field_by_its_name(algo, field, value):
    with pytest.raises(ValueError) as error:
        make_config(algo, {field: value})
    message = str(error.value)
    assert f"{algo}.{field}" in message
    assert repr(value) in message or repr(tuple(value) if isinstance(value, list) else value) in message


AGENT_VALID = [("ddqn", "gamma", 0.0), ("sac", "gamma", 1), ("sac", "tau", 1), ("ddqn", "max_grad_norm", None),
               ("sac", "target_entropy", -2.0), ("td3", "delta", [0.3]), ("sac", "hidden_sizes", [64, 64]),
               ("ddqn", "learning_starts", 0), ("ddqn", "buffer_size", 256), ("sac", "variant", 2019),
               ("ddqn", "epsilon_decay_steps", 0), ("ddqn", "dueling", True), ("ddpg", "hidden_sizes", [64, 32]),
               ("td3", "negative_slope", 0.0), ("ddqn", "hidden_sizes", (np.int64(32),))]


@pytest.mark.parametrize("algo, field, value", AGENT_VALID, ids=[f"{a}.{f}={v!r}" for a, f, v in AGENT_VALID])
def test_an_agent_config_accepts_edge_values(algo, field, value):
    cfg = make_config(algo, {field: value})
    expected = {"variant": str(value)}.get(field, tuple(value) if isinstance(value, list) else value)
    assert getattr(cfg, field) == expected


def test_every_agent_config_field_has_a_rule():
    """A field added to an agent's Config without a rule in CONFIG_RULES fails here."""
    missing = [f"{algo}.{f.name}" for algo, cls in ALGOS.items() for f in dataclasses.fields(cls.Config)
               if rule_for(algo, f.name) is None]
    assert missing == []
    known = {f.name for cls in ALGOS.values() for f in dataclasses.fields(cls.Config)}
    unused = [key for key in CONFIG_RULES if key.rpartition(".")[2] not in known]
    assert unused == []
    for algo in ALGOS:
        assert make_config(algo) == ALGOS[algo].Config()  # the defaults pass their rules


def test_a_config_instance_is_checked_too():
    cfg = dataclasses.replace(make_config("ddqn"), gamma=2.0)
    with pytest.raises(ValueError, match=r"ddqn\.gamma must be a finite number in \[0, 1\], got 2.0"):
        make_config("ddqn", cfg)
    with pytest.raises(ValueError, match=r"unknown algorithm 'ppo'; accepted: \['ddpg', 'ddqn', 'sac', 'td3'\]"):
        make_config("ppo")
    with pytest.raises(ValueError, match=r"unknown ddqn config fields: \['gama'\]; accepted: .*'gamma'"):
        make_config("ddqn", {"gama": 0.9})


# -- the command line ------------------------------------------------------------------------------
TRAIN = ["train", "--algo", "ddqn", "--scenario", "empty", "--observation", "kinematic", "--no-progress", "--steps", "10"]
CLI_BAD = [
    (TRAIN + ["--steps", "0"], "--steps"), (TRAIN + ["--steps", "-5"], "--steps"), (TRAIN + ["--steps", "1e3"], "--steps"),
    (TRAIN + ["--checkpoint-every", "-1"], "--checkpoint-every"), (TRAIN + ["--checkpoint-every", "0"], "--checkpoint-every"),
    (TRAIN + ["--eval-every", "0"], "--eval-every"), (TRAIN + ["--eval-steps", "0"], "--eval-steps"),
    (TRAIN + ["--threads", "0"], "--threads"), (TRAIN + ["--threads", "-1"], "--threads"), (TRAIN + ["--seed", "-1"], "--seed"),
    (TRAIN + ["--algo", "ppo"], "--algo"),
    (TRAIN + ["--env", "frame_skip=0"], "frame_skip"), (TRAIN + ["--env", "reward.speed_limit=nan"], "reward.speed_limit"),
    (TRAIN + ["--env", "start_longitudinal=1e9"], "start_longitudinal"), (TRAIN + ["--env", "nosuch=1"], "nosuch"),
    (TRAIN + ["--observation", "latent", "--env", 'observation_config.motion=["velocity"]'], "observation_config.motion"),
    (TRAIN + ["--set", "gamma=5"], "ddqn.gamma"), (TRAIN + ["--set", "buffer_size=0"], "ddqn.buffer_size"),
    (TRAIN + ["--set", "nosuch=1"], "nosuch"), (TRAIN + ["--set", "gamma"], "--set"),
    (["evaluate", "data/results/ddqn-empty-s0", "--episodes", "-1"], "--episodes"),
    (["evaluate", "data/results/ddqn-empty-s0", "--episodes", "0"], "--episodes"),
    (["evaluate", "runs/no-such-run/model.pt"], "runs/no-such-run/model.pt"),
    (["reproduce", "--seeds", "0"], "--seeds"), (["reproduce", "--workers", "0"], "--workers"),
    (["reproduce", "--steps", "0"], "--steps"), (["reproduce", "--backend", "slurm"], "--backend"),
    (["ablate", "--seeds", "0"], "--seeds"), (["ablate", "--workers", "0"], "--workers"), (["ablate", "--steps", "-1"], "--steps"),
    (["train-vae", "--data", "d", "--out", "o", "--epochs", "0"], "--epochs"),
    (["train-vae", "--data", "d", "--out", "o", "--batch-size", "0"], "--batch-size"),
    (["train-vae", "--data", "d", "--out", "o", "--lr", "-1"], "--lr"), (["train-vae", "--data", "d", "--out", "o", "--lr", "nan"], "--lr"),
    (["train-vae", "--data", "d", "--out", "o", "--lr", "inf"], "--lr"),
    (["train-vae", "--data", "d", "--out", "o", "--max-images", "0"], "--max-images"),
    (["train-vae", "--data", "d", "--out", "o", "--threads", "0"], "--threads"),
    (["collect-birdview", "--out", "o", "--noise", "-1"], "--noise"), (["collect-birdview", "--out", "o", "--noise", "nan"], "--noise"),
    (["collect-birdview", "--out", "o", "--n", "0"], "--n"), (["collect-birdview", "--out", "o", "--birdview", "[1]"], "--birdview"),
    (["collect-birdview", "--out", "o", "--birdview", "{bad"], "--birdview"),
    (["collect-birdview", "--out", "o", "--scenarios", "busy"], "--scenarios"),
    (["collect-birdview", "--out", "o", "--scenarios", ","], "--scenarios"),
]


def _run_in(tmp_path, argv: list[str]) -> list[str]:
    """`argv` with its output folders under tmp_path."""
    argv = list(argv)
    if argv[0] == "train":
        argv += ["--run-dir", str(tmp_path / "run")]
    if argv[0] in ("reproduce", "ablate"):
        argv += ["--results", str(tmp_path / "results"), "--work", str(tmp_path / "work")]
    for flag in ("--out", "--data"):
        if flag in argv:
            argv[argv.index(flag) + 1] = str(tmp_path / argv[argv.index(flag) + 1])
    return argv


@pytest.mark.parametrize("argv, name", CLI_BAD, ids=[" ".join(a[:1] + a[-2:]) for a, _ in CLI_BAD])
def test_the_command_line_refuses_a_bad_flag_in_one_line(tmp_path, capsys, argv, name):
    with pytest.raises(SystemExit) as exit_:
        main(_run_in(tmp_path, argv))
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drlurban: error: "), err
    assert name in err[0]
    assert not (tmp_path / "run" / "model.pt").exists()


def test_debug_prints_the_traceback_above_the_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--debug"] + _run_in(tmp_path, TRAIN + ["--set", "gamma=5"]))
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "make_config" in err
    assert err.strip().splitlines()[-1].startswith("drlurban: error: ddqn.gamma must be a finite number in [0, 1], got 5")


def test_a_bug_keeps_its_traceback_and_an_exit_status_its_own(monkeypatch):
    from drlurban.agents import cli

    def bug(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "run_train", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        main(TRAIN)

    def interrupted(args):
        raise SystemExit(130)

    monkeypatch.setattr(cli, "run_train", interrupted)
    with pytest.raises(SystemExit) as exit_:
        main(TRAIN)
    assert exit_.value.code == 130


def test_argparse_types_name_what_they_accept():
    assert (positive_int("1"), non_negative_int("0"), finite_positive_float("1e-4"), finite_non_negative_float("0")) == (1, 0, 1e-4, 0.0)
    for convert, text, words in [(positive_int, "0", "a positive integer"), (positive_int, "2.5", "a positive integer"),
                                 (non_negative_int, "-1", "a non-negative integer"),
                                 (finite_positive_float, "0", "a finite number > 0"),
                                 (finite_non_negative_float, "-inf", "a finite number >= 0")]:
        with pytest.raises(Exception, match=f"must be {words}, got {text!r}"):
            convert(text)


# -- the VAE's data ---------------------------------------------------------------------------------
@pytest.mark.parametrize("native", [False, True])
def test_bf16_on_a_cpu_without_bfloat16_arithmetic_is_noted(tmp_path, capsys, monkeypatch, native):
    from drlurban.vae import training

    monkeypatch.setattr(training, "cpu_computes_bf16", lambda: native)
    with pytest.raises(SystemExit):  # no dataset there: the run stops after the note
        main(["train-vae", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "vae"), "--bf16"])
    noted = "note: --bf16 on a CPU without bfloat16 arithmetic" in capsys.readouterr().err
    assert noted is not native


def test_the_bf16_probe_agrees_with_the_cpu_flags():
    from pathlib import Path

    from drlurban.vae.training import cpu_computes_bf16

    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        pytest.skip("no /proc/cpuinfo to compare with")
    flags = set(next(line for line in cpuinfo.read_text().splitlines() if line.startswith("flags")).split())
    assert cpu_computes_bf16() == bool(flags & {"avx512_bf16", "amx_tile"})


def test_a_corrupt_shard_is_named(tmp_path, capsys):
    folder = tmp_path / "data"
    folder.mkdir()
    images = np.zeros((2, 64, 64, 3), dtype=np.uint8)
    np.savez_compressed(folder / "shard-00000.npz", images=images)
    (folder / "shard-00001.npz").write_bytes(b"PK\x03\x04 not a zip")
    (folder / dataset.META).write_text(json.dumps({"images": 4, "shards": ["shard-00000.npz", "shard-00001.npz"]}))
    with pytest.raises(ValueError, match="shard-00001.npz is not a readable bird-view shard"):
        dataset.load(folder)
    assert dataset.load(folder, limit=2).shape == (2, 64, 64, 3)  # the good shard alone is read
    with pytest.raises(SystemExit) as exit_:
        main(["train-vae", "--data", str(folder), "--out", str(tmp_path / "vae"), "--epochs", "1"])
    assert exit_.value.code == 2
    assert "shard-00001.npz" in capsys.readouterr().err
    (folder / "shard-00001.npz").unlink()
    with pytest.raises(FileNotFoundError, match="shard-00001.npz is missing"):
        dataset.load(folder)
    (folder / dataset.META).write_text("{not json")
    with pytest.raises(ValueError, match="dataset.json is not a bird-view dataset's description"):
        dataset.load(folder)
