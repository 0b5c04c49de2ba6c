"""The env an agent trains and is scored on: made from a gymnasium id or a function, with
bounded continuous actions rescaled to [-1, 1]^n, the uniformly random action of the first
`learning_starts` decisions, and the identity of the encoder behind a latent observation."""

from __future__ import annotations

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


def random_action(space, rng: np.random.Generator):
    """A uniformly random action of a Discrete or Box space."""
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n))
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(space.low, space.high).astype(space.dtype)
    raise TypeError(f"unsupported action space {space}")
