"""One training loop for every agent, the evaluation, run directories, and `load`.

`train()` works with any gymnasium env whose observation is a Box (a vector, or an HWC uint8
image for DDPG) and whose action space suits the agent (Discrete for DDQN, a bounded Box for
the others; boxes other than [-1, 1]^n are rescaled by `UnitActions`). Each env
step it acts (uniformly random for the first `learning_starts` steps, then the agent's
exploration), stores the transition and makes one gradient step on a mini-batch. Every
`eval_every` steps it evaluates the deterministic policy on a separate env for at least
`eval_steps` steps (whole episodes) and appends a row to `progress.csv`:

    step, episodes, updates, wall_time, sps, train_return_mean, train_episodes,
    eval_return_mean, eval_return_std, eval_length_mean, eval_episodes,
    reach_entrance, reach_first_exit, reach_second_exit, reach_desired_exit, reach_goal,
    <the agent's losses, averaged since the previous row>

`reach_<name>` is the share of evaluation episodes whose final `info["checkpoint"]` (the
highest of the task's five checkpoints reached, 0..5) is at least that checkpoint; empty
when the env does not report checkpoints.

Repeatability: every training episode k starts with `env.reset(seed=f(seed, k))`, every
evaluation episode i with `reset(seed=g(seed, i))` (the same evaluation episodes each time),
and the agent, the buffer and the loop draw from their own generators seeded from `seed`.
The same seed gives the same learning curve on the same machine (CPU, same torch threads).
The thread count matters: it changes the order of floating-point sums, and a policy near
a decision boundary can then drive a different episode (on the empty roundabout, where every
episode is the same, one shipped agent reaches the goal on two threads and stops after the
desired exit on one). `evaluate` therefore runs on one thread by default, as the sweep's
training runs and their evaluations do (`torch_threads`).

Run directory: `config.json` (the settings), `progress.csv`, `model.pt` (the latest agent,
for `load`), `checkpoint.pt` (everything needed to resume: weights, optimizers, counters,
every RNG state, a pickled copy of the training env mid-episode when it can be pickled) and
`buffer.npz` (the replay buffer, unless `save_buffer=False`). A resumed run with the buffer
and the env copy continues exactly as an uninterrupted one; without the env copy it starts a
new (deterministically seeded) episode; without the buffer it refills an empty one.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import os
import pickle
import random
import shutil
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from drlurban.agents.algorithms import ALGOS, make_config
from drlurban.agents.buffer import NStepTransitions, ReplayBuffer
CHECKPOINT_NAMES = ("entrance", "first_exit", "second_exit", "desired_exit", "goal")
TRAIN_STREAM, EVAL_STREAM = 0, 1

EnvSpec = str | Callable[[], gym.Env]


# -- environments -----------------------------------------------------------------------------
def episode_seed(seed: int, stream: int, index: int) -> int:
    """The reset seed of episode `index` of a stream (training 0, evaluation 1)."""
    return int(np.random.SeedSequence([seed, stream, index]).generate_state(1)[0])


def env_factory(env: EnvSpec, env_kwargs: dict | None = None) -> Callable[[], gym.Env]:
    """A function making the env: `env` is a gymnasium id (made with `env_kwargs`) or already
    such a function. (The task's id is registered by drlurban/__init__.py, which has run
    before any module of the package.)"""
    if callable(env):
        return env
    kwargs = dict(env_kwargs or {})

    def make() -> gym.Env:
        return gym.make(env, **kwargs)

    return make


class UnitActions(gym.ActionWrapper):
    """Actions in [-1, 1]^n mapped linearly onto a bounded Box (picklable, unlike
    gymnasium's RescaleAction, so that checkpoints can hold the env)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)

    def action(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return (self.low + 0.5 * (a + 1.0) * (self.high - self.low)).astype(self.env.action_space.dtype)


def _prepare(env: gym.Env) -> gym.Env:
    space = env.action_space
    if isinstance(space, gym.spaces.Box) and not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"continuous agents need a bounded action space, got {space}")
        env = UnitActions(env)
    return env


def random_action(space, rng: np.random.Generator):
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n))
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(space.low, space.high).astype(space.dtype)
    raise TypeError(f"unsupported action space {space}")


# -- evaluation -------------------------------------------------------------------------------
def run_episodes(agent, env: gym.Env, seed: int, *, episodes: int | None = None, min_steps: int | None = None,
                 deterministic: bool = True, stream: int = EVAL_STREAM) -> list[dict]:
    """Runs whole episodes with `agent.act` until `episodes` are done or at least `min_steps`
    steps were taken. One dict an episode: seed, return, length, checkpoint,
    checkpoint_name, termination, collision_kind (from the final info when present)."""
    if (episodes is None) == (min_steps is None):
        raise ValueError("give exactly one of episodes or min_steps")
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
        summary["reach"] = {name: float((reached >= k).mean()) for k, name in enumerate(CHECKPOINT_NAMES, start=1)}
    else:
        summary["reach"] = None
    causes: dict[str, int] = {}
    for e in episodes:
        causes[str(e["termination"])] = causes.get(str(e["termination"]), 0) + 1
    summary["terminations"] = causes
    kinds: dict[str, int] = {}
    for e in episodes:
        if e.get("collision_kind"):
            kinds[e["collision_kind"]] = kinds.get(e["collision_kind"], 0) + 1
    summary["collision_kinds"] = kinds
    return summary


# -- agents -----------------------------------------------------------------------------------
def load(path, device: str = "cpu"):
    """The agent saved at `path` (a model.pt, or a run directory), ready for
    `agent.act(obs, deterministic=True)`."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    data = torch.load(path, map_location=device, weights_only=False)
    algo = data["algo"]
    agent = ALGOS[algo](data["observation_space"], data["action_space"], make_config(algo, data["config"]), device=device)
    agent.nets.load_state_dict(data["nets"])
    return agent


# -- run directories --------------------------------------------------------------------------
def _prepare_run_dir(run_dir: Path, resume: bool, overwrite: bool) -> None:
    if resume:
        if not (run_dir / "checkpoint.pt").exists():
            raise FileNotFoundError(f"nothing to resume: {run_dir / 'checkpoint.pt'} does not exist")
        return
    if run_dir.exists() and any(run_dir.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{run_dir} exists and is not empty; pass resume=True or overwrite=True")
        if not (run_dir / "config.json").exists():
            raise FileExistsError(f"{run_dir} does not look like a run directory (no config.json); not deleting it")
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _save_buffer(buffer: ReplayBuffer, path: Path) -> None:
    state = buffer.state_dict(include_data=True)
    tmp = path.with_name("buffer.tmp.npz")
    np.savez(tmp, **{k: state[k] for k in ("obs", "next_obs", "actions", "rewards", "terminated", "horizons")})
    os.replace(tmp, path)


def _load_buffer(buffer: ReplayBuffer, meta: dict, path: Path) -> None:
    if path.exists() and meta.get("size", 0) > 0:
        with np.load(path) as data:
            buffer.load_state_dict({**meta, **{k: data[k] for k in data.files}})
    else:
        warnings.warn("no saved replay buffer: resuming with an empty one", stacklevel=3)
        buffer.load_state_dict({"rng": meta["rng"]})


def _csv_columns(agent) -> list[str]:
    return [
        "step", "episodes", "updates", "wall_time", "sps", "train_return_mean", "train_episodes",
        "eval_return_mean", "eval_return_std", "eval_length_mean", "eval_episodes",
        *[f"reach_{n}" for n in CHECKPOINT_NAMES], *agent.loss_names,
    ]


def _truncate_csv(path: Path, step: int, eval_every: int) -> None:
    """Keeps the rows a run that never stopped would have had up to `step`."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
        fields = rows[0].keys() if rows else None
    keep = [r for r in rows if int(r["step"]) < step or (int(r["step"]) == step and step % eval_every == 0)]
    if fields is None:
        return
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        w.writeheader()
        w.writerows(keep)


# -- training ---------------------------------------------------------------------------------
def train(
    algo: str,
    env: EnvSpec,
    steps: int,
    seed: int = 0,
    run_dir: str | os.PathLike = "runs/run",
    *,
    env_kwargs: dict | None = None,
    config=None,
    eval_env: EnvSpec | None = None,
    eval_every: int = 5000,
    eval_steps: int = 1000,
    checkpoint_every: int | None = None,
    save_buffer: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    device: str = "cpu",
) -> Path:
    """Trains `algo` ("ddqn", "td3", "sac", "ddpg") for `steps` env steps in total and returns
    the run directory. `config`: the agent's config, or a dict of overrides of its defaults.
    `eval_env` defaults to another instance of `env`. `checkpoint_every` defaults to
    `eval_every`. With `resume=True` the run continues from `run_dir/checkpoint.pt` up to
    `steps`; `overwrite=True` deletes an existing run directory first."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; one of {sorted(ALGOS)}")
    run_dir = Path(run_dir)
    checkpoint_every = checkpoint_every or eval_every
    _prepare_run_dir(run_dir, resume, overwrite)
    make_env = env_factory(env, env_kwargs)
    make_eval_env = env_factory(eval_env, env_kwargs) if eval_env is not None else make_env

    ckpt = torch.load(run_dir / "checkpoint.pt", weights_only=False) if resume else None
    if ckpt is not None:
        if ckpt["algo"] != algo:
            raise ValueError(f"{run_dir} holds a {ckpt['algo']} run, not {algo}")
        cfg = make_config(algo, ckpt["config"])
        if config is not None and make_config(algo, config) != cfg:
            raise ValueError("the config differs from the one of the run being resumed")
        seed = ckpt["seed"]
    else:
        cfg = make_config(algo, config)
        settings = {
            "algo": algo, "seed": seed, "steps": steps, "config": dataclasses.asdict(cfg),
            "env": env if isinstance(env, str) else repr(env), "env_kwargs": env_kwargs or {},
            "eval_every": eval_every, "eval_steps": eval_steps, "checkpoint_every": checkpoint_every,
            "save_buffer": save_buffer, "device": device,
        }
        (run_dir / "config.json").write_text(json.dumps(settings, indent=2, default=str) + "\n")

    # -- build everything from the seed (a resume then overwrites the states) ---------------
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)
    if ckpt is not None and ckpt.get("env") is not None:
        train_env = pickle.loads(ckpt["env"])
    else:
        train_env = _prepare(make_env())
    eval_env_ = _prepare(make_eval_env())
    agent = ALGOS[algo](train_env.observation_space, train_env.action_space, cfg, seed=seed, device=device)
    buffer = ReplayBuffer.for_spaces(train_env.observation_space, train_env.action_space, cfg.buffer_size, seed=seed + 1)
    transitions = NStepTransitions(buffer, getattr(cfg, "n_step", 1), getattr(cfg, "gamma", 1.0))
    rng = np.random.default_rng([seed, 2])  # the initial random actions

    columns = _csv_columns(agent)
    csv_path = run_dir / "progress.csv"
    if ckpt is None:
        t, episodes, wall_offset = 0, 0, 0.0
        train_returns: list[float] = []
        loss_sums: dict[str, torch.Tensor] = {}
        loss_counts: dict[str, int] = {}
        obs, _ = train_env.reset(seed=episode_seed(seed, TRAIN_STREAM, 0))
        agent.reset_noise()
        t_p, ep_return = 0, 0.0
        with open(csv_path, "w", newline="") as f:
            csv.writer(f).writerow(columns)
    else:
        agent.load_state_dict(ckpt["agent"])
        _load_buffer(buffer, ckpt["buffer"], run_dir / "buffer.npz")
        t, episodes, wall_offset = ckpt["step"], ckpt["episodes"], ckpt["wall_time"]
        train_returns, loss_sums, loss_counts = ckpt["train_returns"], ckpt["loss_sums"], ckpt["loss_counts"]
        rng.bit_generator.state = ckpt["rng"]["loop"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        np.random.set_state(ckpt["rng"]["numpy"])
        random.setstate(ckpt["rng"]["python"])
        if ckpt.get("env") is not None:
            obs, t_p, ep_return = ckpt["obs"], ckpt["episode_step"], ckpt["episode_return"]
            transitions.pending.extend(ckpt.get("pending", []))
        else:
            warnings.warn("the training env was not saved: resuming with a new episode", stacklevel=2)
            obs, _ = train_env.reset(seed=episode_seed(seed, TRAIN_STREAM, episodes))
            agent.reset_noise()
            t_p, ep_return = 0, 0.0
        _truncate_csv(csv_path, t, eval_every)

    def save_checkpoint() -> None:
        try:
            env_bytes = pickle.dumps(train_env)
        except Exception as err:  # e.g. an env holding a window or a simulator connection
            warnings.warn(f"could not pickle the training env ({err}); a resume will start a new episode", stacklevel=2)
            env_bytes = None
        buffer_meta = buffer.state_dict(include_data=False)
        if save_buffer:
            _save_buffer(buffer, run_dir / "buffer.npz")
        else:
            buffer_meta["size"] = 0  # nothing to restore
        _atomic_save({
            "algo": algo, "config": dataclasses.asdict(cfg), "seed": seed,
            "step": t, "episodes": episodes, "episode_step": t_p, "episode_return": ep_return, "obs": obs,
            "pending": list(transitions.pending),
            "train_returns": list(train_returns), "loss_sums": dict(loss_sums), "loss_counts": dict(loss_counts),
            "wall_time": wall_offset + time.perf_counter() - start,
            "agent": agent.state_dict(), "buffer": buffer_meta,
            "rng": {"loop": rng.bit_generator.state, "torch": torch.get_rng_state(),
                    "numpy": np.random.get_state(), "python": random.getstate()},
            "env": env_bytes,
        }, run_dir / "checkpoint.pt")
        agent.save(run_dir / "model.pt")

    def log_row() -> dict:
        nonlocal last_t, last_time
        now = time.perf_counter()
        ev = summarize(run_episodes(agent, eval_env_, seed, min_steps=eval_steps))
        row: dict[str, Any] = {
            "step": t, "episodes": episodes, "updates": agent.n_updates,
            "wall_time": round(wall_offset + now - start, 3),
            "sps": round((t - last_t) / max(now - last_time, 1e-9), 2),
            "train_return_mean": float(np.mean(train_returns)) if train_returns else "",
            "train_episodes": len(train_returns),
            "eval_return_mean": ev["return_mean"], "eval_return_std": ev["return_std"],
            "eval_length_mean": ev["length_mean"], "eval_episodes": ev["episodes"],
        }
        for name in CHECKPOINT_NAMES:
            row[f"reach_{name}"] = ev["reach"][name] if ev["reach"] else ""
        for k in agent.loss_names:
            row[k] = float(loss_sums[k]) / loss_counts[k] if loss_counts.get(k) else ""
        with open(csv_path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=columns).writerow(row)
        if t % eval_every == 0:  # an extra row at the end of a run leaves the sums to the next row on the grid
            train_returns.clear()
            loss_sums.clear()
            loss_counts.clear()
        last_t, last_time = t, time.perf_counter()
        return row

    start = last_time = time.perf_counter()
    last_t = t
    bar = tqdm(total=steps, initial=t, disable=not progress, desc=f"{algo} seed {seed}", dynamic_ncols=True)
    try:
        while t < steps:
            if t < cfg.learning_starts:
                action = random_action(train_env.action_space, rng)
            else:
                action = agent.explore(obs, step=t, episode_step=t_p)
            next_obs, reward, terminated, truncated, _ = train_env.step(action)
            transitions.add(obs, action, float(reward), next_obs, terminated, episode_over=terminated or truncated)
            obs, ep_return, t_p = next_obs, ep_return + float(reward), t_p + 1

            if t >= cfg.learning_starts and len(buffer) >= cfg.batch_size:
                for k, v in agent.update(buffer.sample(cfg.batch_size)).items():
                    loss_sums[k] = loss_sums[k] + v if k in loss_sums else v
                    loss_counts[k] = loss_counts.get(k, 0) + 1
            t += 1

            if terminated or truncated:
                train_returns.append(ep_return)
                episodes += 1
                obs, _ = train_env.reset(seed=episode_seed(seed, TRAIN_STREAM, episodes))
                agent.reset_noise()
                t_p, ep_return = 0, 0.0

            if t % eval_every == 0 or t == steps:
                row = log_row()
                bar.set_postfix(eval_return=f"{row['eval_return_mean']:.2f}", episodes=episodes)
            if t % checkpoint_every == 0 or t == steps:
                save_checkpoint()
            bar.update(1)
    finally:
        bar.close()
        train_env.close()
        eval_env_.close()
    return run_dir


# -- evaluation of a saved agent --------------------------------------------------------------
@contextlib.contextmanager
def torch_threads(threads: int | None):
    """Runs the block on `threads` torch CPU threads (None: leave them as they are), then
    restores the previous count."""
    before = torch.get_num_threads()
    if threads is not None:
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def evaluate(agent_path, env: EnvSpec | None = None, episodes: int = 50, seed: int = 0, *,
             env_kwargs: dict | None = None, csv_path=None, deterministic: bool = True, device: str = "cpu",
             threads: int | None = 1) -> dict:
    """Evaluates a saved agent (a model.pt or a run directory) for `episodes` episodes and
    returns `summarize()`'s dict (return mean/std, `reach` = success rate at each of the five
    checkpoints, `terminations` = counts by cause) plus `per_episode`. `env` defaults to the
    env id and kwargs recorded in the run's config.json (`env_kwargs` update those). With
    `csv_path`, one row an episode is written there. `threads`: torch threads during the
    evaluation (default 1, as in the sweep, whose published episodes it then repeats
    exactly; None: the caller's setting)."""
    with torch_threads(threads):
        return _evaluate(Path(agent_path), env, episodes, seed, env_kwargs, csv_path, deterministic, device)


def _evaluate(agent_path: Path, env, episodes, seed, env_kwargs, csv_path, deterministic, device) -> dict:
    agent = load(agent_path, device=device)
    if env is None:
        settings_path = (agent_path if agent_path.is_dir() else agent_path.parent) / "config.json"
        if not settings_path.exists():
            raise ValueError("no env given and no config.json next to the agent")
        settings = json.loads(settings_path.read_text())
        env, env_kwargs = settings["env"], {**settings.get("env_kwargs", {}), **(env_kwargs or {})}
    eval_env = _prepare(env_factory(env, env_kwargs)())
    try:
        per_episode = run_episodes(agent, eval_env, seed, episodes=episodes, deterministic=deterministic)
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
