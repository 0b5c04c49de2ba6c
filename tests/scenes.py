"""Constructed scenes for the observation tests: poses put by hand on an env's road."""

import numpy as np
from highway_env.vehicle.kinematics import Vehicle


def place(env, ego, others=(), view=None):
    """Put the ego at (x, y, heading) and other vehicles at theirs; restart the history."""
    env.ego.position = np.array(ego[:2], dtype=float)
    env.ego.heading = float(ego[2])
    env.road.vehicles[:] = [env.ego] + [Vehicle(env.road, np.array(p[:2], dtype=float), p[2], 0.0) for p in others]
    view = view or env.observation
    view.reset()
    return view


def ahead(x, y, heading, distance, right=0.0):
    """The point `distance` ahead of and `right` to the right of a pose (y south)."""
    c, s = np.cos(heading), np.sin(heading)
    return (x + distance * c - right * s, y + distance * s + right * c, heading)
