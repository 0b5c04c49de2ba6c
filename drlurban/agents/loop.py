"""The training loop of every agent, as the pseudocode reads:

    for t = 0 .. steps - 1:
        a = uniformly random while t < learning_starts, else the agent's exploration
        take a for one decision; store (s, a, r, s', d) in the replay buffer D
        once t >= learning_starts and D holds a mini-batch: one gradient step on a mini-batch from D
        at an episode's end: reset the env (the next training seed)
        every eval_every decisions: score the greedy policy, append a row to progress.csv
        every agent_every decisions: save the agent (agents/step-N.pt)
        every checkpoint_every decisions: commit a checkpoint (resume continues from it)

Each call of `train` works with any gymnasium env whose observation is a Box (a vector, or
an HWC uint8 image for DDPG) and whose action space suits the agent (Discrete for DDQN, a
bounded Box for the others, rescaled to [-1, 1]^n by `envs.UnitActions`).

progress.csv, one row per evaluation:

    step, episodes, updates, wall_time, sps, train_return_mean, train_episodes,
    eval_return_mean, eval_return_std, eval_length_mean, eval_episodes,
    reach_entrance, reach_first_exit, reach_second_exit, reach_desired_exit, reach_goal,
    <the agent's losses, averaged since the previous row>

`reach_<name>` is the share of evaluation episodes whose final `info["checkpoint"]` is at
least that checkpoint; empty when the env does not report checkpoints.

Repeatability: training episode k starts with `reset(seed=episode_seed(seed, TRAINING, k))`,
evaluation episode i with `reset(seed=episode_seed(seed, EVALUATION_DURING_TRAINING, i))`,
and the agent, the buffer and the loop draw from their own generators seeded from `seed`: the
same seed gives the same learning curve on the same machine (CPU, same torch threads).

Resume is exact: the loop's state (`LoopState`), the agent's, the buffer's and every RNG's
are saved as plain data (`run_folder`), and the training env is rebuilt by resetting it with
its episode's seed and replaying the episode's actions; a resumed run then continues as an
uninterrupted one (tests/test_agents_loop.py). If the replay does not give back the saved
observation, resume stops and says so.
"""

from __future__ import annotations

import dataclasses
import os
import random
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from drlurban.agents import plain
from drlurban.agents.algorithms import ALGOS, make_config
from drlurban.agents.buffer import NStepTransitions, ReplayBuffer
from drlurban.agents.envs import EnvSpec, check_encoder, encoder_digest, env_factory, prepare, random_action
from drlurban.agents.evaluation import run_episodes, summarize
from drlurban.agents.run_folder import BUFFER_FIELDS, ProgressLog, RunFolder
from drlurban.sim.checks import integer
from drlurban.task.vocabulary import CHECKPOINTS, TRAINING, episode_seed

POSITIVE = integer(1)

#: Settings of a run that a resume must not change (`steps` may grow).
FIXED_ON_RESUME = ("algo", "seed", "config", "env", "env_kwargs", "eval_every", "eval_steps", "checkpoint_every",
                   "agent_every", "save_buffer")


@dataclass
class LoopState:
    """Where the loop is: made fresh, restored from a checkpoint and written to one.

    step is t, the decisions taken; episode_step is t_p, the decisions into the current
    training episode, whose actions so far are `episode_actions` (replayed on resume);
    `pending` holds the n-step transitions not yet written to the buffer; the returns and
    loss sums are those since the last row of progress.csv."""

    step: int = 0
    episodes: int = 0
    episode_step: int = 0
    episode_return: float = 0.0
    episode_actions: list = field(default_factory=list)
    pending: list = field(default_factory=list)
    train_returns: list = field(default_factory=list)
    loss_sums: dict = field(default_factory=dict)
    loss_counts: dict = field(default_factory=dict)
    wall_time: float = 0.0
    obs: Any = None

    def record(self, action, reward: float) -> None:
        self.episode_actions.append(action)
        self.episode_return += float(reward)
        self.episode_step += 1

    def end_episode(self) -> None:
        self.train_returns.append(self.episode_return)
        self.episodes += 1
        self.episode_step, self.episode_return, self.episode_actions = 0, 0.0, []

    def add_losses(self, losses: dict) -> None:
        for k, v in losses.items():
            self.loss_sums[k] = self.loss_sums[k] + v if k in self.loss_sums else v
            self.loss_counts[k] = self.loss_counts.get(k, 0) + 1

    def clear_row(self) -> None:
        self.train_returns.clear()
        self.loss_sums.clear()
        self.loss_counts.clear()


@dataclass
class Run:
    """Everything one training run works with, built from its settings and seed."""

    algo: str
    cfg: Any
    seed: int
    agent: Any
    buffer: ReplayBuffer
    transitions: NStepTransitions
    rng: np.random.Generator
    train_env: Any
    eval_env: Any

    @classmethod
    def build(cls, algo: str, cfg, seed: int, make_env, make_eval_env, device: str) -> "Run":
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        random.seed(seed)
        train_env, eval_env = prepare(make_env()), prepare(make_eval_env())
        agent = ALGOS[algo](train_env.observation_space, train_env.action_space, cfg, seed=seed, device=device)
        buffer = ReplayBuffer.for_spaces(train_env.observation_space, train_env.action_space, cfg.buffer_size, seed=seed + 1)
        transitions = NStepTransitions(buffer, getattr(cfg, "n_step", 1), getattr(cfg, "gamma", 1.0))
        rng = np.random.default_rng([seed, 2])  # the initial random actions
        return cls(algo, cfg, seed, agent, buffer, transitions, rng, train_env, eval_env)

    def start_episode(self, state: LoopState):
        obs, _ = self.train_env.reset(seed=episode_seed(self.seed, TRAINING, state.episodes))
        self.agent.reset_noise()
        return obs

    # -- checkpoints ----------------------------------------------------------------------
    def checkpoint(self, state: LoopState) -> dict:
        state.pending = list(self.transitions.pending)
        return plain.to_plain({
            "algo": self.algo, "seed": self.seed, "loop": dataclasses.asdict(state),
            "agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(include_data=False),
            "rng": {"loop": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                    "numpy": np.random.get_state(), "python": random.getstate()},
        })

    def restore(self, checkpoint: dict, buffer: dict | None) -> LoopState:
        checkpoint = plain.from_plain(checkpoint)
        state = LoopState(**checkpoint["loop"])
        self.agent.load_state_dict(checkpoint["agent"])
        if buffer is None:
            warnings.warn("no saved replay buffer: resuming with an empty one", stacklevel=3)
            self.buffer.load_state_dict({"rng": checkpoint["buffer"]["rng"]})
        else:
            self.buffer.load_state_dict({**checkpoint["buffer"], **buffer})
        self.transitions.pending.extend(state.pending)
        obs = self.replay_episode(state)
        self.rng.bit_generator.state = checkpoint["rng"]["loop"]
        torch.set_rng_state(checkpoint["rng"]["torch"])
        np.random.set_state(checkpoint["rng"]["numpy"])
        random.setstate(checkpoint["rng"]["python"])
        state.obs = obs
        return state

    def replay_episode(self, state: LoopState):
        """The training env back where the checkpoint left it: reset with the episode's seed,
        then the episode's actions again."""
        obs, _ = self.train_env.reset(seed=episode_seed(self.seed, TRAINING, state.episodes))
        for action in state.episode_actions:
            obs, *_ = self.train_env.step(action)
        if not np.array_equal(np.asarray(obs), np.asarray(state.obs)):
            raise RuntimeError(
                f"resume cannot continue exactly: replaying training episode {state.episodes} ({state.episode_step} "
                "decisions) did not give back the saved observation (the env is not deterministic given its reset "
                "seed and actions, or its code changed since the checkpoint)")
        return obs


def _columns(agent) -> list[str]:
    return [
        "step", "episodes", "updates", "wall_time", "sps", "train_return_mean", "train_episodes",
        "eval_return_mean", "eval_return_std", "eval_length_mean", "eval_episodes",
        *[f"reach_{n}" for n in CHECKPOINTS], *agent.loss_names,
    ]


def _progress_row(run: Run, state: LoopState, eval_steps: int, sps: float) -> dict:
    ev = summarize(run_episodes(run.agent, run.eval_env, run.seed, min_steps=eval_steps))
    row: dict[str, Any] = {
        "step": state.step, "episodes": state.episodes, "updates": run.agent.n_updates,
        "wall_time": round(state.wall_time, 3), "sps": round(sps, 2),
        "train_return_mean": float(np.mean(state.train_returns)) if state.train_returns else "",
        "train_episodes": len(state.train_returns),
        "eval_return_mean": ev["return_mean"], "eval_return_std": ev["return_std"],
        "eval_length_mean": ev["length_mean"], "eval_episodes": ev["episodes"],
    }
    for name in CHECKPOINTS:
        row[f"reach_{name}"] = ev["reach"][name] if ev["reach"] else ""
    for k in run.agent.loss_names:
        row[k] = float(state.loss_sums[k]) / state.loss_counts[k] if state.loss_counts.get(k) else ""
    return row


def _settings(algo, seed, steps, cfg, env, env_kwargs, eval_every, eval_steps, checkpoint_every, agent_every,
              save_buffer, device) -> dict:
    return {
        "algo": algo, "seed": seed, "steps": steps, "config": dataclasses.asdict(cfg),
        "env": env if isinstance(env, str) else repr(env), "env_kwargs": env_kwargs or {},
        "eval_every": eval_every, "eval_steps": eval_steps, "checkpoint_every": checkpoint_every,
        "agent_every": agent_every, "save_buffer": save_buffer, "device": device,
    }


def _record_encoder(folder: RunFolder, settings: dict, env, recorded: str | None) -> None:
    """Adds the digest of the encoder behind the observation (if any) to the run's settings
    (config.json: `encoder_sha256`); a resume with another encoder than the run's `recorded`
    one is refused."""
    check_encoder(recorded, env, f"the run {folder.path} (resumed)")
    digest = encoder_digest(env)
    if digest and settings.get("encoder_sha256") != digest:
        settings["encoder_sha256"] = digest
        folder.write_settings(settings)


def _differences(have, want, where: str) -> list[str]:
    if isinstance(have, dict) and isinstance(want, dict):
        return [d for k in sorted(set(have) | set(want), key=str)
                for d in _differences(have.get(k, "(unset)"), want.get(k, "(unset)"), f"{where}.{k}")]
    return [] if have == want else [f"{where}: {have!r} in the run, {want!r} now"]


def _check_resume(recorded: dict, wanted: dict, run_dir: Path, defaults: dict | None = None) -> None:
    """Refuses a resume whose settings differ from the run's (naming each), except `steps`.
    An agent setting the run does not record reads as its default (`defaults`): settings are
    only added with a default that keeps the agent as it was before them."""
    plain_wanted = plain.json_round_trip(wanted)
    if defaults is not None and isinstance(recorded.get("config"), dict):
        recorded = {**recorded, "config": {**plain.json_round_trip(defaults), **recorded["config"]}}
    differ = [d for k in FIXED_ON_RESUME if k in recorded for d in _differences(recorded[k], plain_wanted.get(k), k)]
    if differ:
        raise ValueError(f"cannot resume {run_dir} with other settings than it was started with: " + "; ".join(differ))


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
    agent_every: int = 20_000,
    save_buffer: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    device: str = "cpu",
) -> Path:
    """Trains `algo` ("ddqn", "td3", "sac", "ddpg") for `steps` decisions in total and returns
    the run directory. `config`: the agent's config, or a dict of overrides of its defaults.
    `eval_env` defaults to another instance of `env`. `checkpoint_every` defaults to
    `eval_every`. With `resume=True` the run continues from its committed checkpoint up to
    `steps` (with the settings it was started with); `overwrite=True` deletes an existing run
    directory first."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; accepted: {sorted(ALGOS)}")
    for name, value in (("steps", steps), ("eval_every", eval_every), ("eval_steps", eval_steps),
                        ("agent_every", agent_every)):
        POSITIVE.check(name, value)
    if checkpoint_every is not None:
        POSITIVE.check("checkpoint_every", checkpoint_every)
    checkpoint_every = checkpoint_every or eval_every
    cfg = make_config(algo, config)
    settings = _settings(algo, seed, steps, cfg, env, env_kwargs, eval_every, eval_steps, checkpoint_every,
                         agent_every, save_buffer, device)
    with RunFolder.open(run_dir, resume=resume, overwrite=overwrite) as folder:
        recorded = {}
        if resume:
            recorded = folder.settings()
            if config is None or isinstance(config, dict):  # the run's own agent settings, and the changes asked for
                cfg = make_config(algo, {**recorded["config"], **(config or {})})
                settings["config"] = dataclasses.asdict(cfg)
            _check_resume(recorded, settings, folder.path, dataclasses.asdict(make_config(algo)))
            if "encoder_sha256" in recorded:  # kept until the encoder is checked, after the env is made
                settings["encoder_sha256"] = recorded["encoder_sha256"]
        folder.write_settings(settings)
        make_env = env_factory(env, env_kwargs)
        make_eval_env = env_factory(eval_env, env_kwargs) if eval_env is not None else make_env
        run = Run.build(algo, cfg, seed, make_env, make_eval_env, device)
        try:
            _record_encoder(folder, settings, run.train_env, recorded.get("encoder_sha256"))
            _loop(run, folder, steps, resume, eval_every, eval_steps, checkpoint_every, agent_every, save_buffer, progress)
        finally:
            run.train_env.close()
            run.eval_env.close()
    return Path(run_dir)


def _loop(run: Run, folder: RunFolder, steps: int, resume: bool, eval_every: int, eval_steps: int,
          checkpoint_every: int, agent_every: int, save_buffer: bool, progress: bool) -> None:
    """The loop of the module's docstring; the state lives in one `LoopState`."""
    log = ProgressLog(folder.path / "progress.csv", _columns(run.agent))
    if resume:
        state = run.restore(*folder.load_checkpoint())
        log.truncate(state.step, eval_every)
    else:
        state = LoopState()
        state.obs = run.start_episode(state)
        log.start()
    cfg, agent, buffer = run.cfg, run.agent, run.buffer
    started, wall_before = time.perf_counter(), state.wall_time
    last_step, last_time = state.step, started
    bar = tqdm(total=steps, initial=state.step, disable=not progress, desc=f"{run.algo} seed {run.seed}", dynamic_ncols=True)
    try:
        while state.step < steps:
            t = state.step
            if t < cfg.learning_starts:
                action = random_action(run.train_env.action_space, run.rng)
            else:
                action = agent.explore(state.obs, step=t, episode_step=state.episode_step)
            next_obs, reward, terminated, truncated, _ = run.train_env.step(action)
            run.transitions.add(state.obs, action, float(reward), next_obs, terminated, episode_over=terminated or truncated)
            state.record(action, reward)
            state.obs = next_obs
            if t >= cfg.learning_starts and len(buffer) >= cfg.batch_size:
                state.add_losses(agent.update(buffer.sample(cfg.batch_size)))
            state.step += 1
            if terminated or truncated:
                state.end_episode()
                state.obs = run.start_episode(state)

            state.wall_time = wall_before + time.perf_counter() - started
            if state.step % eval_every == 0 or state.step == steps:
                now = time.perf_counter()
                row = _progress_row(run, state, eval_steps, (state.step - last_step) / max(now - last_time, 1e-9))
                log.append(row)
                if state.step % eval_every == 0:  # an extra row at the end of a run leaves the sums to the next row
                    state.clear_row()
                last_step, last_time = state.step, time.perf_counter()
                bar.set_postfix(eval_return=f"{row['eval_return_mean']:.2f}", episodes=state.episodes)
            if state.step % agent_every == 0:
                folder.save_agent(agent, state.step)
            if state.step % checkpoint_every == 0 or state.step == steps:
                data = buffer.state_dict(include_data=True) if save_buffer else None
                folder.commit(run.checkpoint(state), agent, state.step,
                              {k: data[k] for k in BUFFER_FIELDS} if data is not None and len(buffer) else None)
            bar.update(1)
    finally:
        bar.close()
