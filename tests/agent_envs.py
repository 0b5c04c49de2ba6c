"""Tiny environments the agents must solve in a few seconds (the identity-style checks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class Reach1D(gym.Env):
    """Move a point on a line to a target: obs (x, g), action a in [-1, 1] moves x by
    0.5 a (or Discrete(3): a in {-1, 0, 1}); reward -|x - g| after the move; 8 steps.

    A random policy scores about -7, moving straight to the target about -1.5. The final
    info carries a "checkpoint" (steps ended within 0.1 of the target, at most 5) and a
    "termination" cause, like the roundabout task's.
    """

    horizon = 8

    def __init__(self, discrete: bool = False):
        self.discrete = discrete
        self.observation_space = gym.spaces.Box(-3.0, 3.0, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(3) if discrete else gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self):
        return np.array([self.x, self.g], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.g = self.np_random.uniform(-1.0, 1.0, 2)
        self.t, self.near = 0, 0
        return self._obs(), {}

    def step(self, action):
        a = float(action) - 1.0 if self.discrete else float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0))
        self.x = float(np.clip(self.x + 0.5 * a, -3.0, 3.0))
        self.t += 1
        dist = abs(self.x - self.g)
        self.near += dist < 0.1
        truncated = self.t >= self.horizon
        info = {"checkpoint": min(5, self.near), "termination": "time_limit"} if truncated else {}
        return self._obs(), -dist, False, truncated, info


class BrightnessImage(gym.Env):
    """One-step task on 16x16x3 uint8 images whose brightness encodes a target g in [-1, 1]:
    the reward for action a is -|a - g| and the episode ends. A policy that ignores the
    image scores about -0.5 at best, one that reads it close to 0."""

    def __init__(self, size: int = 16):
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.size = size

    def _obs(self):
        return np.full((self.size, self.size, 3), int(round((self.g + 1.0) * 127.5)), dtype=np.uint8)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.g = float(self.np_random.uniform(-1.0, 1.0))
        return self._obs(), {}

    def step(self, action):
        r = -abs(float(np.asarray(action).reshape(-1)[0]) - self.g)
        return self._obs(), r, True, False, {}
