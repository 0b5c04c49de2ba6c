"""The env an agent trains and is scored on: made from a gymnasium id or a function, with
bounded continuous actions rescaled to [-1, 1]^n, the uniformly random action of the first
`learning_starts` decisions, the identity of the encoder behind a latent observation, and the
env a saved run's agent learned in (`recorded_env`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np

EnvSpec = str | Callable[[], gym.Env]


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
    """Actions in [-1, 1]^n mapped linearly onto a bounded Box (the agents' squashed policies
    act in [-1, 1]^n)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)

    def action(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return (self.low + 0.5 * (a + 1.0) * (self.high - self.low)).astype(self.env.action_space.dtype)


def prepare(env: gym.Env) -> gym.Env:
    """`env`, wrapped in `UnitActions` when its actions are a bounded Box other than [-1, 1]^n."""
    space = env.action_space
    if isinstance(space, gym.spaces.Box) and not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"continuous agents need a bounded action space, got {space}")
        env = UnitActions(env)
    return env


def encoder_digest(env: gym.Env) -> str | None:
    """The SHA-256 of the VAE weights whose encoder makes `env`'s observation (the task's
    latent observation, drlurban.vae.latent), or None for an observation without one."""
    observation = getattr(env.unwrapped, "observation", None)
    return getattr(observation, "encoder_digest", None)


def check_encoder(recorded: str | None, env: gym.Env, where: str) -> None:
    """Raises ValueError when a run recorded the digest of the encoder its agent learned with
    and `env`'s encoder has another: the agent would read a latent it never saw, and drive
    blind without a word. A run that recorded none (or an env without an encoder) passes."""
    have = encoder_digest(env)
    if recorded and have and have != recorded:
        raise ValueError(f"the agent in {where} learned from the latent of the VAE weights with SHA-256 {recorded[:12]}..., "
                         f"but this env's encoder has {have[:12]}...: name the weights it was trained with in "
                         "observation_config.vae (the run's config.json records its env settings)")


def recorded_env_kwargs(settings: dict) -> dict:
    """The env keywords a run's settings (its config.json) record, with the VAE behind a latent
    observation named where the run named none: the shipped weights (data/vae*/vae.pt) whose
    SHA-256 the run recorded (`encoder_sha256`), or, for a run that recorded neither,
    data/vae/vae.pt (`CPU_BUDGET_WEIGHTS`), the default VAE when runs recorded neither. So a run's
    agent is given the latent it learned from whatever the default VAE is now. Raises
    ValueError for a recorded digest that no shipped VAE has (name its weights in
    observation_config.vae)."""
    from drlurban.vae.model import CPU_BUDGET_WEIGHTS, SHIPPED_WEIGHTS, resolve_weights, weights_digest

    kwargs = json.loads(json.dumps(settings.get("env_kwargs") or {}))  # a deep copy
    config = kwargs.get("config") or {}
    if (kwargs.get("observation") or config.get("observation")) != "latent" or "vae" in (config.get("observation_config") or {}):
        return kwargs
    recorded = settings.get("encoder_sha256")
    if recorded is None:
        vae = str(CPU_BUDGET_WEIGHTS)
    else:
        found = [w for w in SHIPPED_WEIGHTS if resolve_weights(w).is_file() and weights_digest(w) == recorded]
        if not found:
            raise ValueError(f"the run learned from the latent of VAE weights with SHA-256 {recorded[:12]}..., which none of "
                             f"the shipped VAEs {list(SHIPPED_WEIGHTS)} has: name its weights in observation_config.vae")
        vae = found[0]
    kwargs["config"] = {**config, "observation_config": {**(config.get("observation_config") or {}), "vae": vae}}
    return kwargs


def recorded_env(run: str | Path, **overrides) -> gym.Env:
    """The env a run's agent learned in: the env id and keywords of its config.json
    (`recorded_env_kwargs`: its VAE, the encoder's precision, the motion inputs, ...), with
    `overrides` on top (e.g. scenario="empty", render_mode="rgb_array"; a "config" mapping is
    merged into the recorded one), and its encoder checked against the one the run recorded.
    `run`: a run folder, or a model.pt in one. Use it to replay a saved agent: an env made
    with the defaults may feed it another encoder's latent, without a word."""
    folder = Path(run)
    folder = folder if folder.is_dir() else folder.parent
    settings = json.loads((folder / "config.json").read_text())
    kwargs = recorded_env_kwargs(settings)
    extra = dict(overrides)
    if "config" in extra:
        kwargs["config"] = {**(kwargs.get("config") or {}), **extra.pop("config")}
    kwargs.update(extra)
    env = gym.make(settings["env"], **kwargs)
    check_encoder(settings.get("encoder_sha256"), env, str(folder))
    return env


def random_action(space, rng: np.random.Generator):
    """A uniformly random action of a Discrete or Box space."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n))
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(space.low, space.high).astype(space.dtype)
    raise TypeError(f"unsupported action space {space}")
