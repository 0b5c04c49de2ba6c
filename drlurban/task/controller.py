"""A scripted route follower: pure pursuit on the route polyline plus speed control.

It is the paper's "simple controller" that drives around the roundabout to collect the
VAE's unlabeled bird-views (it may drive badly: with `noise` it wanders off the lane and
sometimes collides, which the paper says does not matter), and a baseline to compare the
learned agents with.

Steering: pure pursuit towards the route point `lookahead` metres ahead of the car's
progress; the curvature kappa = 2 sin(eta) / L_d that reaches it is turned into highway-env's
front-wheel angle through its bicycle model (heading rate = v sin(beta) / (l / 2),
beta = arctan(tan(delta) / 2)). Speed: a P controller towards `target_speed`, braking
(IDM-like) for a vehicle ahead on the route and, before the entrance, for traffic on the
circle that is about to pass the entry point.
"""

from __future__ import annotations

import numpy as np

from drlurban.sim.scene import ACCELERATION_RANGE, STEERING_RANGE


class RouteFollower:
    """Drives the task env's ego along its route. `act(env)` returns a continuous action.

    noise: standard deviation of Gaussian noise added to both normalised action components,
    held for `noise_hold` decisions, so that the car really leaves the lane at times.
    """

    def __init__(
        self,
        target_speed: float = 5.0,
        lookahead: float = 6.0,
        noise: float = 0.0,
        noise_hold: int = 5,
        yield_gap: float = 3.0,
        stop_before: float = 9.0,
        seed: int | None = None,
    ):
        self.target_speed = target_speed
        self.lookahead = lookahead
        self.noise = noise
        self.noise_hold = noise_hold
        self.yield_gap = yield_gap
        self.stop_before = stop_before
        self.rng = np.random.default_rng(seed)
        self._held = np.zeros(2)
        self._hold_left = 0

    def act(self, env) -> np.ndarray:
        task = env.unwrapped
        ego, route, proj = task.ego, task.route, task.projection
        # Lateral: pure pursuit.
        lookahead = max(self.lookahead, 1.2 * ego.speed)
        target = route.position_at(proj.progress + lookahead)
        offset = target - ego.position
        eta = np.arctan2(offset[1], offset[0]) - ego.heading
        distance = max(np.hypot(*offset), 1e-3)
        curvature = 2.0 * np.sin(eta) / distance
        sin_beta = np.clip(curvature * ego.LENGTH / 2.0, -0.99, 0.99)
        steering = float(np.arctan(2.0 * np.tan(np.arcsin(sin_beta))))
        # Longitudinal: speed tracking, then the constraints of the traffic.
        acceleration = 1.5 * (self.target_speed - ego.speed)
        gap = self._gap_ahead(task)
        if gap is not None:
            desired = 4.0 + 1.5 * ego.speed
            acceleration = min(acceleration, 3.0 * (gap - desired) / desired)
        if self._must_yield(task):
            # Stop at a line `stop_before` metres before the entry point, clear of the circle.
            to_line = task.route.checkpoint_s[0] - self.stop_before - task.projection.progress
            acceleration = min(acceleration, -(ego.speed**2) / (2.0 * max(to_line, 0.3)))
        action = np.array([acceleration / ACCELERATION_RANGE, steering / STEERING_RANGE])
        if self.noise > 0:
            if self._hold_left == 0:
                self._held = self.rng.normal(0.0, self.noise, size=2)
                self._hold_left = self.noise_hold
            self._hold_left -= 1
            action = action + self._held
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def act_discrete(self, env) -> int:
        """The discrete action of `env` (its `discrete_actions`) nearest to `act(env)`."""
        a = self.act(env)
        controls = np.array([a[0] * ACCELERATION_RANGE, a[1] * STEERING_RANGE])
        table = np.array(env.discrete_actions)
        scale = np.array([ACCELERATION_RANGE, STEERING_RANGE])
        return int(np.argmin((((table - controls) / scale) ** 2).sum(axis=1)))

    # -- traffic ----------------------------------------------------------------------
    def _gap_ahead(self, task) -> float | None:
        """Distance along the route to the nearest vehicle on it ahead (within 30 m)."""
        ego, route, proj = task.ego, task.route, task.projection
        best = None
        for vehicle in task.road.vehicles:
            if vehicle is ego:
                continue
            if np.hypot(*(vehicle.position - ego.position)) > 35.0:
                continue
            other = route.project(vehicle.position, hint=proj.progress + 10.0)
            ahead = other.progress - proj.progress
            if 0.0 < ahead < 30.0 and other.distance < 2.5:
                gap = ahead - vehicle.LENGTH
                best = gap if best is None else min(best, gap)
        return best

    def _must_yield(self, task) -> bool:
        """Before the entrance: is a car on the circle about to pass the entry point?"""
        route, proj = task.route, task.projection
        entry_s = route.checkpoint_s[0]
        to_entry = entry_s - proj.progress
        if not self.stop_before - 1.0 < to_entry < self.stop_before + 12.0:
            return False
        entry_point = route.position_at(entry_s)
        for vehicle in task.road.vehicles:
            if vehicle is task.ego:
                continue
            radius = np.hypot(*vehicle.position)
            if not 17.0 < radius < 27.0:  # on the circle
                continue
            rel = vehicle.position - entry_point
            distance = np.hypot(*rel)
            approaching = np.dot(vehicle.velocity, -rel) > 0
            if approaching and distance < self.yield_gap * max(vehicle.speed, 1.0) + 6.0:
                return True
        return False
