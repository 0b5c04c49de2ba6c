"""The replay buffer D: a ring of the last `capacity` transitions (s, a, r, s', d, h), and
`NStepTransitions`, which writes n-step transitions into it.

Storage is preallocated numpy: observations keep their space's dtype, so latent states
(64 float32 a state) cost 256 bytes and front-view images (64x64x3 uint8) 12 KiB each
(`np.zeros` only commits memory as it is written). Mini-batches are drawn uniformly, with the
buffer's own seeded generator, and returned as torch tensors without further copies.
`d` is `terminated` only: an episode cut by a time limit still bootstraps from s'. `h` is the
number of rewards summed in r (1 but for n-step transitions): the target discounts the
bootstrap from s' by gamma^h.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch


class ReplayBuffer:
    def __init__(self, obs_shape, obs_dtype, action_shape, action_dtype, capacity: int, seed: int = 0):
        self.capacity = int(capacity)
        self.obs = np.zeros((self.capacity, *obs_shape), dtype=obs_dtype)
        self.next_obs = np.zeros((self.capacity, *obs_shape), dtype=obs_dtype)
        self.actions = np.zeros((self.capacity, *action_shape), dtype=action_dtype)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.terminated = np.zeros(self.capacity, dtype=np.float32)
        self.horizons = np.ones(self.capacity, dtype=np.float32)
        self.pos = 0  # next slot to write
        self.size = 0  # filled slots
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_spaces(cls, observation_space, action_space, capacity: int, seed: int = 0) -> "ReplayBuffer":
        obs_dtype = np.uint8 if observation_space.dtype == np.uint8 else np.float32
        if action_space.shape == ():  # Discrete
            return cls(observation_space.shape, obs_dtype, (), np.int64, capacity, seed)
        return cls(observation_space.shape, obs_dtype, action_space.shape, np.float32, capacity, seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool, horizon: int = 1) -> None:
        i = self.pos
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.horizons[i] = horizon
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, size=batch_size)
        return {
            "obs": torch.from_numpy(self.obs[idx]),
            "action": torch.from_numpy(self.actions[idx]),
            "reward": torch.from_numpy(self.rewards[idx]),
            "next_obs": torch.from_numpy(self.next_obs[idx]),
            "terminated": torch.from_numpy(self.terminated[idx]),
            "horizon": torch.from_numpy(self.horizons[idx]),
        }

    # -- saving -----------------------------------------------------------------------------
    def state_dict(self, include_data: bool = True) -> dict:
        state = {"pos": self.pos, "size": self.size, "capacity": self.capacity, "rng": self.rng.bit_generator.state}
        if include_data:
            n = self.size
            state.update(
                obs=self.obs[:n], next_obs=self.next_obs[:n], actions=self.actions[:n],
                rewards=self.rewards[:n], terminated=self.terminated[:n], horizons=self.horizons[:n],
            )
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restores contents when `state` has them; otherwise only the sampling generator (the
        buffer then starts empty)."""
        self.rng.bit_generator.state = state["rng"]
        if "obs" not in state:
            self.pos = self.size = 0
            return
        if state["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity {self.capacity} != saved {state['capacity']}")
        n = int(state["size"])
        self.obs[:n] = state["obs"]
        self.next_obs[:n] = state["next_obs"]
        self.actions[:n] = state["actions"]
        self.rewards[:n] = state["rewards"]
        self.terminated[:n] = state["terminated"]
        self.horizons[:n] = state.get("horizons", 1.0)  # buffers saved before n-step transitions: all 1
        self.pos, self.size = int(state["pos"]), n


class NStepTransitions:
    """Writes the transitions of the running episode into a buffer as n-step ones:

        (s_t, a_t, r_t + gamma r_{t+1} + ... + gamma^(h-1) r_{t+h-1}, s_{t+h}, d, h)

    with h = n, or fewer for the last transitions of an episode, which sum the rewards to its
    end (d: the episode terminated at s_{t+h}; one cut by the time limit bootstraps from it,
    with gamma^h). n = 1 writes each transition as it comes. `pending` holds the last up to
    n - 1 steps of the episode, not yet written (saved with a checkpoint)."""

    def __init__(self, buffer: ReplayBuffer, n: int, gamma: float):
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n-step transitions need an integer n >= 1, got {n!r}")
        self.buffer, self.n, self.gamma = buffer, n, float(gamma)
        self.pending: deque = deque()  # (s, a, r) of the steps not yet written

    def add(self, obs, action, reward: float, next_obs, terminated: bool, episode_over: bool) -> None:
        self.pending.append((obs, action, float(reward)))
        if len(self.pending) == self.n:
            self._write_first(next_obs, terminated)
        if episode_over:
            while self.pending:
                self._write_first(next_obs, terminated)

    def _write_first(self, next_obs, terminated: bool) -> None:
        ret = sum(self.gamma**k * r for k, (_, _, r) in enumerate(self.pending))
        obs, action, _ = self.pending[0]
        self.buffer.add(obs, action, ret, next_obs, terminated, horizon=len(self.pending))
        self.pending.popleft()
