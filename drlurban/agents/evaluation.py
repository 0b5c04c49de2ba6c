"""Scoring an agent: whole episodes on seeded resets, their summary (return, the share reaching
each checkpoint, how they ended), and `evaluate` for a saved agent.

Every episode i of a stream starts with `env.reset(seed=episode_seed(seed, stream, i))`
(drlurban.task.vocabulary): the same seed and stream give the same episodes. The torch
thread count changes the order of floating-point sums, and a policy near a decision boundary
can then drive a different episode, so `evaluate` runs on one thread by default, as the
sweep's training runs and their evaluations do (`torch_threads`).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from drlurban.agents import run_folder
from drlurban.agents.algorithms import load
from drlurban.agents.envs import EnvSpec, check_encoder, env_factory, prepare, recorded_env_kwargs
from drlurban.sim.checks import integer
from drlurban.task.vocabulary import CHECKPOINTS, EVALUATION_DURING_TRAINING, TEST, episode_seed

POSITIVE = integer(1)

#: The checkpoint names, in order (the task's vocabulary).
CHECKPOINT_NAMES = CHECKPOINTS


def run_episodes(agent, env: gym.Env, seed: int, *, episodes: int | None = None, min_steps: int | None = None,
                 deterministic: bool = True, stream: int = EVALUATION_DURING_TRAINING) -> list[dict]:
    """Runs whole episodes with `agent.act` until `episodes` are done or at least `min_steps`
    steps were taken. One dict an episode: seed, return, length, checkpoint,
    checkpoint_name, termination, collision_kind (from the final info when present)."""
    if (episodes is None) == (min_steps is None):
        raise ValueError("give exactly one of episodes or min_steps")
    for name, value in (("episodes", episodes), ("min_steps", min_steps)):
        if value is not None:
            POSITIVE.check(name, value)
    out, total = [], 0
    while (episodes is not None and len(out) < episodes) or (min_steps is not None and total < min_steps):
        s = episode_seed(seed, stream, len(out))
        obs, info = env.reset(seed=s)
        ret, length, done = 0.0, 0, False
        while not done:
            obs, r, terminated, truncated, info = env.step(agent.act(obs, deterministic=deterministic))
            ret += float(r)
            length += 1
            done = terminated or truncated
        total += length
        out.append({
            "seed": s, "return": ret, "length": length,
            "checkpoint": info.get("checkpoint"), "checkpoint_name": info.get("checkpoint_name"),
            "termination": info.get("termination", "terminated" if terminated else "truncated"),
            "collision_kind": (info.get("collision") or {}).get("kind", ""),
        })
    return out


def summarize(episodes: list[dict]) -> dict:
    """Mean and std of the returns, the share reaching each checkpoint, termination counts
    and, for collisions, their kinds (rear_end, hit_from_behind, side)."""
    returns = np.array([e["return"] for e in episodes], dtype=np.float64)
    summary: dict[str, Any] = {
        "episodes": len(episodes),
        "return_mean": float(returns.mean()) if len(returns) else math.nan,
        "return_std": float(returns.std()) if len(returns) else math.nan,
        "length_mean": float(np.mean([e["length"] for e in episodes])) if episodes else math.nan,
    }
    if episodes and all(e["checkpoint"] is not None for e in episodes):
        reached = np.array([int(e["checkpoint"]) for e in episodes])
        summary["reach"] = {name: float((reached >= k).mean()) for k, name in enumerate(CHECKPOINTS, start=1)}
    else:
        summary["reach"] = None
    summary["terminations"] = _counts(str(e["termination"]) for e in episodes)
    summary["collision_kinds"] = _counts(e["collision_kind"] for e in episodes if e.get("collision_kind"))
    return summary


def _counts(values) -> dict[str, int]:
    counts: dict[str, int] = {}
    for v in values:
        counts[v] = counts.get(v, 0) + 1
    return counts


@contextlib.contextmanager
def torch_threads(threads: int | None):
    """Runs the block on `threads` torch CPU threads (None: leave them as they are), then
    restores the previous count."""
    before = torch.get_num_threads()
    if threads is not None:
        if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def scored_in_float64(run) -> bool:
    """Whether the run folder `run` drives its greedy episodes in float64: its agent's
    `precision`, and its latent encoder's where it sees the latent, are "float64"
    (drlurban.agents.common.Agent.greedy). Such a run's episodes replay the same on any x86-64
    CPU, with the simulation's numpy loops as `import drlurban` sets them
    (drlurban.sim.numpy_loops); a float32 run's only on a CPU that rounds as the one that
    scored it."""
    settings = json.loads((Path(run) / "config.json").read_text())
    env_kwargs = settings.get("env_kwargs") or {}
    observation_config = (env_kwargs.get("config") or {}).get("observation_config") or {}
    encoder = env_kwargs.get("observation") != "latent" or observation_config.get("precision") == "float64"
    return (settings.get("config") or {}).get("precision") == "float64" and encoder


def check_fits(agent, env: gym.Env, where: str) -> None:
    """Raises ValueError, naming both, when the agent's observation or action space is not
    the env's (an agent of another algorithm, another observation or another task)."""
    for kind in ("action_space", "observation_space"):
        have, want = getattr(agent, kind), getattr(env, kind)
        if have != want:
            raise ValueError(f"the agent in {where} ({agent.name}) has the {kind.replace('_', ' ')} {have}, but the env "
                             f"gives {want}: it was trained for another algorithm's actions, observation or task")


def evaluate(agent_path, env: EnvSpec | None = None, episodes: int = 50, seed: int = 0, *,
             stream: int = TEST, env_kwargs: dict | None = None, csv_path=None, deterministic: bool = True,
             device: str = "cpu", threads: int | None = 1) -> dict:
    """Evaluates a saved agent (a model.pt or a run directory) on `episodes` episodes of
    `stream` from base seed `seed` and returns `summarize()`'s dict plus `per_episode`.
    `env` defaults to the env id and kwargs recorded in the run's config.json, its VAE named
    (drlurban.agents.envs.recorded_env_kwargs; `env_kwargs` update those). With `csv_path`,
    one row an episode is written there. `threads`: torch threads during the evaluation
    (default 1; None: the caller's setting)."""
    POSITIVE.check("episodes", episodes)
    with torch_threads(threads):
        return _evaluate(Path(agent_path), env, episodes, seed, stream, env_kwargs, csv_path, deterministic, device)


def _evaluate(agent_path: Path, env, episodes, seed, stream, env_kwargs, csv_path, deterministic, device) -> dict:
    agent = load(run_folder.model_path(agent_path) if agent_path.is_dir() else agent_path, device=device)
    settings_path = (agent_path if agent_path.is_dir() else agent_path.parent) / "config.json"
    settings = json.loads(settings_path.read_text()) if settings_path.is_file() else None
    if env is None:
        if settings is None:
            raise ValueError(f"no env given and no config.json next to the agent {agent_path}")
        env, env_kwargs = settings["env"], {**recorded_env_kwargs(settings), **(env_kwargs or {})}
    eval_env = prepare(env_factory(env, env_kwargs)())
    try:
        check_fits(agent, eval_env, str(agent_path))
        check_encoder((settings or {}).get("encoder_sha256"), eval_env, str(agent_path))
        per_episode = run_episodes(agent, eval_env, seed, episodes=episodes, deterministic=deterministic, stream=stream)
    finally:
        eval_env.close()
    results = summarize(per_episode)
    results["per_episode"] = per_episode
    if csv_path is not None:
        with open(csv_path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(per_episode[0].keys()))
            w.writeheader()
            w.writerows(per_episode)
    return results
