"""The vehicles of the fast simulation: highway-env's dynamics and IDM/MOBIL decisions,
with the same floating-point operations and fewer numpy round trips.

Each method here is highway-env 1.12's, line for line, with three kinds of change only:

* lane coordinates and headings come from the road's `LaneView` and `LaneTable` (exact, see
  `drlurban.sim.fast_lanes`);
* `np.clip` of one scalar becomes `clip`, which returns the same value (numpy 2 keeps `x`
  itself when it equals a bound, so `-0.0` stays `-0.0`, and propagates NaN);
* 2-vectors are unpacked to Python floats around the transcendental calls, which are still
  numpy's scalar functions, and around `np.dot`, which is still called on 2-vectors.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.kinematics import Vehicle

from drlurban.sim.fast_road import FastRoad
from drlurban.sim.scene import EgoVehicle, TrafficVehicle


def clip(x, low, high):
    """`np.clip(x, low, high)` for one scalar, without the ufunc overhead."""
    return min(max(x, low), high)


def _longitudinal(road, lane, obj) -> float:
    if isinstance(road, FastRoad):
        return road.longitudinal(lane, obj)
    return lane.local_coordinates(obj.position)[0]


class FastVehicle(Vehicle):
    """Kinematic bicycle step and lane distance of highway-env's `Vehicle`.

    The closest-lane update that ends each step is left to a `FastRoad` stepping all its
    vehicles (it computes them together afterwards); elsewhere it happens at once, as in
    highway-env.
    """

    _direction_cache: tuple | None = None

    def step(self, dt: float) -> None:
        self.clip_actions()
        delta_f = self.action["steering"]
        beta = np.arctan(1 / 2 * np.tan(delta_f))
        speed = self.speed
        angle = self.heading + beta
        position = self.position
        x, y = position.tolist()
        # self.position += self.speed * np.array([cos, sin]) * dt, element by element
        x = x + speed * np.cos(angle) * dt
        y = y + speed * np.sin(angle) * dt
        if self.impact is not None:
            x = x + self.impact[0]
            y = y + self.impact[1]
            self.crashed = True
            self.impact = None
        position[0] = x
        position[1] = y
        self.heading += speed * np.sin(beta) / (self.LENGTH / 2) * dt
        self.speed += self.action["acceleration"] * dt
        self.on_state_update()

    def on_state_update(self) -> None:
        pending = getattr(self.road, "deferred_lane_updates", None)
        if pending is not None:
            pending.append(self)
            return
        super().on_state_update()

    def lane_distance_to(self, other, lane=None) -> float:
        if not other:
            return np.nan
        if not lane:
            lane = self.lane
        road = self.road
        if isinstance(road, FastRoad):
            return road.lane_distance(lane, self, other)
        return lane.local_coordinates(other.position)[0] - lane.local_coordinates(self.position)[0]

    def velocity_and_direction(self) -> tuple[float, float, np.ndarray]:
        """`self.velocity` as two floats, and `self.direction`, computed once per state."""
        heading, speed = self.heading, self.speed
        cache = self._direction_cache
        if cache is None or cache[0] != heading or cache[1] != speed:
            c, s = np.cos(heading), np.sin(heading)
            cache = self._direction_cache = (heading, speed, speed * c, speed * s, np.array([c, s]))
        return cache[2], cache[3], cache[4]


def _velocity_and_direction(vehicle) -> tuple[float, float, np.ndarray]:
    """`vehicle.velocity` as two floats, and `vehicle.direction`."""
    if isinstance(vehicle, FastVehicle):
        return vehicle.velocity_and_direction()
    vx, vy = vehicle.velocity.tolist()
    return vx, vy, vehicle.direction


class FastEgoVehicle(EgoVehicle, FastVehicle):
    """drlurban's ego on the fast kinematics (`BrakeToStop.step` runs first, as in `EgoVehicle`)."""


class FastTrafficVehicle(TrafficVehicle, FastVehicle):
    """drlurban's traffic (highway-env's IDM/MOBIL vehicle, braking to a stop) on the fast road.

    `step` runs `BrakeToStop.step`, then `IDMVehicle.step`, then the fast kinematics: the
    same sequence as `TrafficVehicle`.
    """

    def act(self, action=None):
        road = self.road
        if self.crashed or not isinstance(road, FastRoad) or not road.fast:
            return super().act(action)
        previous = road.freeze()
        try:
            # Lateral: MOBIL
            self.follow_road()
            if self.enable_lane_change:
                self.change_lane_policy()
            steering = self.steering_control(self.target_lane_index)
            steering = clip(steering, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)
            # Longitudinal: IDM
            front_vehicle, rear_vehicle = road.neighbour_vehicles(self, self.lane_index)
            acceleration = self.acceleration(
                ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle
            )
            # When changing lane, check both current and target lanes
            if self.lane_index != self.target_lane_index:
                front_vehicle, rear_vehicle = road.neighbour_vehicles(
                    self, self.target_lane_index
                )
                target_idm_acceleration = self.acceleration(
                    ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle
                )
                acceleration = min(acceleration, target_idm_acceleration)
            acceleration = clip(acceleration, -self.ACC_MAX, self.ACC_MAX)
        finally:
            road.unfreeze(previous)
        self.action = {"steering": steering, "acceleration": acceleration}

    def follow_road(self) -> None:
        network = self.road.network
        lane = network.get_lane(self.target_lane_index)
        # lane.after_end(self.position)
        if _longitudinal(self.road, lane, self) > lane.length - lane.VEHICLE_LENGTH / 2:
            self.target_lane_index = network.next_lane(
                self.target_lane_index,
                route=self.route,
                position=self.position,
                np_random=self.road.np_random,
            )

    def steering_control(self, target_lane_index) -> float:
        road = self.road
        target_lane = road.network.get_lane(target_lane_index)
        view, row = road.view_of(self) if isinstance(road, FastRoad) else (None, None)
        col = None if view is None else view.table.column_of.get(id(target_lane))
        if col is None:
            return super().steering_control(target_lane_index)
        longitudinal, lateral = view.lanes.coordinates(row, col)
        speed = self.speed
        lane_future_heading = view.table.heading_at(col, longitudinal + speed * self.TAU_PURSUIT)

        # Lateral position control
        lateral_speed_command = -self.KP_LATERAL * lateral
        # Lateral speed to heading
        heading_command = np.arcsin(clip(lateral_speed_command / utils.not_zero(speed), -1, 1))
        heading_ref = lane_future_heading + clip(heading_command, -np.pi / 4, np.pi / 4)
        # Heading control
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        # Heading rate to steering angle
        slip_angle = np.arcsin(
            clip(self.LENGTH / 2 / utils.not_zero(speed) * heading_rate_command, -1, 1)
        )
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        steering_angle = clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)
        return float(steering_angle)

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1
            - np.power(
                max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)),
                self.DELTA,
            )
        )
        if front_vehicle:
            d = ego_vehicle.lane_distance_to(front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2
            )
        return acceleration

    def desired_gap(self, ego_vehicle, front_vehicle=None, projected: bool = True) -> float:
        d0 = self.DISTANCE_WANTED
        tau = self.TIME_WANTED
        ab = -self.COMFORT_ACC_MAX * self.COMFORT_ACC_MIN
        if projected:
            ex, ey, direction = _velocity_and_direction(ego_vehicle)
            fx, fy, _ = _velocity_and_direction(front_vehicle)
            # np.dot(ego_vehicle.velocity - front_vehicle.velocity, ego_vehicle.direction)
            dv = np.dot(np.array((ex - fx, ey - fy)), direction)
        else:
            dv = ego_vehicle.speed - front_vehicle.speed
        d_star = d0 + ego_vehicle.speed * tau + ego_vehicle.speed * dv / (2 * np.sqrt(ab))
        return d_star
