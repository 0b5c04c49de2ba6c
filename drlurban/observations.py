"""Observations of the task env, chosen by name (`config["observation"]`).

Each observation type gets the env at construction and answers three calls:
`space` (a gymnasium space), `reset()` at the start of an episode, `tick()` after every
simulation tick (so that histories can be kept at the simulation's rate), and `observe()`
at every decision. New types register themselves in `OBSERVATIONS`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from gymnasium import spaces

OBSERVATIONS: dict[str, Callable] = {}


def register(name: str):
    def decorator(cls):
        OBSERVATIONS[name] = cls
        return cls

    return decorator


def make_observation(name: str, env):
    if name not in OBSERVATIONS:
        raise ValueError(f"unknown observation {name!r}; accepted: {sorted(OBSERVATIONS)}")
    return OBSERVATIONS[name](env)


@register("kinematic")
class KinematicObservation:
    """A small state vector, for quick experiments without images.

    Ego: speed / 10, sin and cos of the heading error to the route, lateral offset / 4,
    progress / route length. Then the `N` nearest other vehicles within `RANGE` metres, in
    the ego's frame (x forward, y right), nearest first: presence (1/0), dx / RANGE,
    dy / RANGE, dvx / 10, dvy / 10; absent vehicles are zeros.
    """

    N = 6
    RANGE = 40.0

    def __init__(self, env):
        self.env = env
        size = 5 + 5 * self.N
        self.space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)

    def reset(self) -> None:
        pass

    def tick(self) -> None:
        pass

    def observe(self) -> np.ndarray:
        env = self.env
        ego = env.ego
        proj = env.projection
        error = ego.heading - proj.heading
        out = np.zeros(self.space.shape, dtype=np.float32)
        out[:5] = (
            ego.speed / 10.0,
            np.sin(error),
            np.cos(error),
            proj.lateral / 4.0,
            proj.progress / env.route.length,
        )
        c, s = np.cos(ego.heading), np.sin(ego.heading)
        rotation = np.array([[c, s], [-s, c]])  # world -> ego frame
        others = []
        for vehicle in env.road.vehicles:
            if vehicle is ego:
                continue
            offset = vehicle.position - ego.position
            distance = float(np.hypot(*offset))
            if distance <= self.RANGE:
                others.append((distance, rotation @ offset, rotation @ (vehicle.velocity - ego.velocity)))
        others.sort(key=lambda item: item[0])
        for k, (_, rel, vel) in enumerate(others[: self.N]):
            out[5 + 5 * k : 10 + 5 * k] = (1.0, rel[0] / self.RANGE, rel[1] / self.RANGE, vel[0] / 10.0, vel[1] / 10.0)
        return out
