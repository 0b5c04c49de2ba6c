"""The ego's route through the roundabout and the task's five checkpoints.

The route is what the paper's route planner hands the agent: a polyline of way points to
follow. Ours runs along highway-env's lanes: the south approach, the sine lane that joins
the circle, the circle's outer lane past the east and north exits, the west exit's sine lane
and the straight west exit road. highway-env's lanes do not touch where an entry or an exit
meets the circle (the ends lie 5.6 m apart), so the lane centre lines are resampled every
`SPACING` metres and smoothed by a moving average over `SMOOTHING` metres; on the circle
this moves the line inwards by about 0.1 m.

Progress along the route is tracked with a window around the last known progress, so that
a car never jumps from the entry to the exit road across the island.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.road import RoadNetwork

from drlurban.task.vocabulary import CHECKPOINTS

#: The route's lanes, in driving order (highway-env lane indices).
ROUTE_LANES = (
    ("ser", "ses", 0),
    ("ses", "se", 0),
    ("se", "ex", 1),
    ("ex", "ee", 1),
    ("ee", "nx", 1),
    ("nx", "ne", 1),
    ("ne", "wx", 1),
    ("wx", "wxs", 0),
    ("wxs", "wxr", 0),
)
SPACING = 0.5  # [m]
SMOOTHING = 8.0  # [m], width of the moving average
#: Progress window of `Route.project`: metres behind and ahead of the last progress.
WINDOW = (10.0, 20.0)


@dataclass
class Projection:
    """Where a point lies relative to the route."""

    progress: float  # arc length s of the closest route point [m]
    lateral: float  # signed distance to the route, positive to the right of it [m]
    heading: float  # route heading at that point [rad]

    @property
    def distance(self) -> float:
        """d in the paper's r_o: the distance to the route baseline [m]."""
        return abs(self.lateral)


class Route:
    """A smoothed polyline with arc length, headings and checkpoint positions.

    Checkpoints (arc length s_k along the route):
    - entrance: the circle's node "se", where the south entry joins the circle;
    - first_exit: the node "ee", past the east exit ("ex");
    - second_exit: the node "ne", past the north exit ("nx");
    - desired_exit: 8 m into the west exit's sine lane, clear of the circle;
    - goal: `goal_distance` metres west of the roundabout's centre on the west exit road.
    A checkpoint is reached when the progress passes s_k while the car is within
    `checkpoint_tolerance` metres of the route (the circle's inner lane, 4 m away, counts).
    """

    def __init__(
        self,
        network: RoadNetwork,
        start_longitudinal: float,
        goal_distance: float = 50.0,
        behind: float = 10.0,
        beyond_goal: float = 20.0,
        checkpoint_tolerance: float = 4.5,
    ):
        last = network.get_lane(ROUTE_LANES[-1])
        # The west exit road runs along x: the goal lies `goal_distance` west of the centre.
        goal_longitudinal = goal_distance - abs(float(last.position(0, 0)[0]))
        pieces = []
        for index in ROUTE_LANES:
            lane = network.get_lane(index)
            start = max(0.0, start_longitudinal - behind) if index == ROUTE_LANES[0] else 0.0
            end = goal_longitudinal + beyond_goal if lane is last else lane.length
            n = max(2, int(np.ceil((end - start) / SPACING)) + 1)
            pieces.append(np.array([lane.position(s, 0) for s in np.linspace(start, end, n)]))
        raw = np.concatenate(pieces)
        self.points = _smooth(_resample(raw, SPACING), int(round(SMOOTHING / SPACING)))
        deltas = np.diff(self.points, axis=0)
        lengths = np.hypot(deltas[:, 0], deltas[:, 1])
        self.s = np.concatenate([[0.0], np.cumsum(lengths)])
        self.headings = np.arctan2(deltas[:, 1], deltas[:, 0])  # one per segment
        self.length = float(self.s[-1])
        self.checkpoint_tolerance = checkpoint_tolerance
        marks = [
            network.get_lane(("se", "ex", 1)).position(0, 0),
            network.get_lane(("ee", "nx", 1)).position(0, 0),
            network.get_lane(("ne", "wx", 1)).position(0, 0),
            network.get_lane(("wx", "wxs", 0)).position(8.0, 0),
            last.position(goal_longitudinal, 0),
        ]
        self.checkpoint_positions = np.array(marks)
        self.checkpoint_s = np.array([self.project(p).progress for p in marks])

    def project(self, position, hint: float | None = None) -> Projection:
        """Closest point of the route, searched near `hint` (arc length) if given."""
        p = np.asarray(position, dtype=np.float64)
        if hint is None:
            lo, hi = 0, len(self.points) - 1
        else:
            lo = max(0, int(np.searchsorted(self.s, hint - WINDOW[0])) - 1)
            hi = min(len(self.points) - 1, int(np.searchsorted(self.s, hint + WINDOW[1])) + 1)
        a = self.points[lo:hi]
        ab = self.points[lo + 1 : hi + 1] - a
        ap = p - a
        seg_len2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", ap, ab) / seg_len2, 0.0, 1.0)
        closest = a + t[:, None] * ab
        gaps = p - closest
        dist2 = np.einsum("ij,ij->i", gaps, gaps)
        i = int(np.argmin(dist2))
        seg = lo + i
        cross = ab[i, 0] * gaps[i, 1] - ab[i, 1] * gaps[i, 0]
        lateral = float(np.sqrt(dist2[i])) * (1.0 if cross >= 0 else -1.0)
        progress = float(self.s[seg] + t[i] * np.sqrt(seg_len2[i]))
        return Projection(progress, lateral, float(self.headings[seg]))

    def position_at(self, s: float) -> np.ndarray:
        """The route point at arc length s (clamped to the route)."""
        s = float(np.clip(s, 0.0, self.length))
        return np.array([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])])

    def checkpoints_reached(self, projection: Projection) -> int:
        """How many checkpoints this projection has passed (0..5)."""
        if projection.distance > self.checkpoint_tolerance:
            return 0
        return int(np.searchsorted(self.checkpoint_s, projection.progress, side="right"))


def _resample(points: np.ndarray, spacing: float) -> np.ndarray:
    deltas = np.diff(points, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(deltas[:, 0], deltas[:, 1]))])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])
    points, s = points[keep], s[keep]
    grid = np.linspace(0.0, s[-1], int(np.ceil(s[-1] / spacing)) + 1)
    return np.stack([np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])], axis=1)


def _smooth(points: np.ndarray, width: int) -> np.ndarray:
    """Moving average; both ends are straight lanes, extended linearly so they stay put."""
    half = width // 2
    head = points[0] + (points[0] - points[1]) * np.arange(half, 0, -1)[:, None]
    tail = points[-1] + (points[-1] - points[-2]) * np.arange(1, half + 1)[:, None]
    padded = np.concatenate([head, points, tail])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(2)], axis=1)
