"""The highway-env scene: the roundabout's road network, the ego vehicle and the traffic.

This is the first stage of the data flow (scene -> task -> bird-view -> encoder -> agent).
The road is highway-env's own roundabout (`roundabout-v1`: a circle of radius 20 m with two
lanes, four entries and four exits), built by highway-env's code so that every lane is the
stock one. The traffic is ours: the "dense" scenario, our stand-in for the paper's 100 CARLA
vehicles, keeps vehicles entering from all four approaches throughout the episode, each
choosing a random exit and slowing down behind the vehicle in front (highway-env's IDM
vehicles).

The classes that simulate the scene are chosen through a `Simulation` record, so that an
accelerated implementation can stand in for the stock one without changing this file.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from types import SimpleNamespace

import numpy as np
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from drlurban.sim.checks import Rule, check_table, integer, number, sequence

#: The ego's actuator limits: acceleration in [-3, 3] m/s^2, front-wheel angle in
#: [-0.3, 0.3] rad (the task maps its actions onto these).
ACCELERATION_RANGE = 3.0  # [m/s^2]
STEERING_RANGE = 0.3  # [rad]
#: Circle lanes of the roundabout (highway-env's node names, in driving order).
CIRCLE_NODES = ("se", "ex", "ee", "nx", "ne", "wx", "we", "sx")
#: Entry roads: (far straight lane, sine lane joining the circle) per approach.
ENTRIES = {
    "south": (("ser", "ses", 0), ("ses", "se", 0)),
    "east": (("eer", "ees", 0), ("ees", "ee", 0)),
    "north": (("ner", "nes", 0), ("nes", "ne", 0)),
    "west": (("wer", "wes", 0), ("wes", "we", 0)),
}
#: Exit roads (destination node names that IDM vehicles plan their route to).
EXIT_DESTINATIONS = ("exr", "nxr", "wxr", "sxr")
#: The exit a vehicle coming from an approach would take to turn back; never chosen.
_OWN_EXIT = {"south": "sxr", "east": "exr", "north": "nxr", "west": "wxr"}


class BrakeToStop:
    """Braking stops a car; it never drives it backwards.

    highway-env's vehicles accept any negative acceleration down to MIN_SPEED = -40 m/s, so
    an IDM vehicle squeezed behind another in a queue reverses at several m/s (seen here at
    -7 m/s, backing across the roundabout's island). Mixed in before a highway-env vehicle
    class, this bounds each tick's deceleration so that the speed ends at zero.
    """

    MIN_SPEED = 0.0

    def step(self, dt: float) -> None:
        self.clip_actions()
        self.action["acceleration"] = max(self.action["acceleration"], -self.speed / dt)
        super().step(dt)


class EgoVehicle(BrakeToStop, Vehicle):
    """highway-env's kinematic bicycle, steered and accelerated by the agent itself.

    Action: {"acceleration": m/s^2, "steering": front-wheel angle in rad}.
    """

    MAX_SPEED = 20.0


class TrafficVehicle(BrakeToStop, IDMVehicle):
    """highway-env's IDM (car following) and MOBIL (lane changes) vehicle, braking to a stop."""


@dataclass(frozen=True)
class Simulation:
    """The classes that simulate a scene.

    `network` and `road` subclass highway-env's `RoadNetwork` and `Road`; `ego` subclasses
    `EgoVehicle`; `other` subclasses `TrafficVehicle`. The stock record uses highway-env's
    road classes unchanged and its vehicles with only `BrakeToStop` added.
    """

    name: str
    network: type
    road: type
    ego: type
    other: type


STOCK = Simulation("stock", RoadNetwork, Road, EgoVehicle, TrafficVehicle)


def build_network(network_cls: type = RoadNetwork) -> RoadNetwork:
    """The roundabout's road network, lane for lane as highway-env's `roundabout-v1`."""
    shim = SimpleNamespace(
        np_random=np.random.default_rng(0),
        config={"show_trajectories": False, "neighbour_vehicles_connected_lanes": True},
    )
    RoundaboutEnv._make_road(shim)  # highway-env's own geometry code
    network = network_cls()
    network.graph = shim.road.network.graph
    return network


def build_road(np_random: np.random.Generator, sim: Simulation = STOCK) -> Road:
    """An empty road on the roundabout network, simulated by `sim`'s classes."""
    return sim.road(
        network=build_network(sim.network),
        np_random=np_random,
        record_history=False,
        neighbour_vehicles_connected_lanes=True,  # as roundabout-v1
    )


def _placement_lanes(network: RoadNetwork) -> list[tuple[str, str, int]]:
    lanes = []
    for _from, successors in network.graph.items():
        for _to, group in successors.items():
            for k in range(len(group)):
                lanes.append((_from, _to, k))
    return lanes


@dataclass
class TrafficConfig:
    """The traffic of a scenario (see `Traffic`); every field is checked at construction
    (`traffic_rules`: the error names "traffic.<field>", the value and what is accepted)."""

    initial_vehicles: int = 0
    spawn_rate: float = 0.0  # new vehicles per second on each approach
    speed_range: tuple[float, float] = (5.0, 8.0)  # initial and desired speed [m/s]
    spawn_distance: float = 85.0  # where new vehicles appear, from the centre [m]
    clearance: float = 12.0  # least distance between a new vehicle and any other [m]
    ego_clearance: float = 20.0  # least distance between a new vehicle and the ego [m]
    placement_radius: float = 70.0  # initial vehicles lie within this of the centre [m]
    despawn_distance: float = 95.0  # vehicles farther than this from the centre leave [m]
    deadlock_time: float = 3.0  # a car stopped this long is checked for a deadlock [s]

    def __post_init__(self) -> None:
        check_table(traffic_rules(), {f.name: getattr(self, f.name) for f in fields(self)}, "traffic")
        low, high = self.speed_range
        if low > high:
            raise ValueError(f"traffic.speed_range must be (low, high) with low <= high, got {self.speed_range!r}")
        if self.spawn_distance >= self.despawn_distance:
            raise ValueError(f"traffic.spawn_distance must be below traffic.despawn_distance ({self.despawn_distance!r}: "
                             f"new vehicles would leave at once), got {self.spawn_distance!r}")


#: Most initial vehicles asked for: far more than fit on the lanes near the centre (each is
#: tried 20 times, so that a larger number would only make every reset slower).
MAX_INITIAL_VEHICLES = 100


@functools.cache
def traffic_rules() -> dict[str, Rule]:
    """What each `TrafficConfig` field accepts. New vehicles appear on the straight part of
    an entry road (`spawn_distance` from the centre) and the initial ones on lanes that come
    within `placement_radius` of it: both ranges come from the road's geometry (to 0.1 m)."""
    network = build_network()
    straight = network.get_lane(ENTRIES["south"][0])
    near = float(np.linalg.norm(straight.position(straight.length, 0)))
    innermost = min(min(np.linalg.norm(lane.position(0, 0)), np.linalg.norm(lane.position(lane.length, 0)))
                    for lane in (network.get_lane(index) for index in _placement_lanes(network)))
    return {
        "initial_vehicles": integer(0, MAX_INITIAL_VEHICLES),
        "spawn_rate": number(0, unit="vehicles/s per approach"),
        "speed_range": sequence(number(0, TrafficVehicle.MAX_SPEED), f"finite numbers (m/s) in [0, {TrafficVehicle.MAX_SPEED}]",
                                length=2),
        "spawn_distance": number(math.ceil(near * 10) / 10, math.floor((near + straight.length) * 10) / 10, unit="m"),
        "clearance": number(0, unit="m"),
        "ego_clearance": number(0, unit="m"),
        "placement_radius": number(math.ceil(innermost * 10) / 10, unit="m"),
        "despawn_distance": number(0, low_open=True, unit="m"),
        "deadlock_time": number(0, low_open=True, unit="s"),
    }


class Traffic:
    """The other vehicles: an initial population and a stream entering from each approach.

    At reset, `initial_vehicles` vehicles are placed at random on the lanes within
    `placement_radius` of the centre, at least `clearance` apart (and `ego_clearance` from
    the ego). Every tick, each approach (south, east, north, west, in that order) starts a
    new vehicle `spawn_distance` from the centre with probability `spawn_rate * dt`, if the
    spot is clear. Each vehicle picks a random exit (never the one beside its own entry)
    and drives it with highway-env's IDM (longitudinal) and MOBIL (lane change) models,
    at a desired speed drawn from `speed_range`. Vehicles that are far away, or that crashed
    into each other, leave the scene.

    Deadlocks: highway-env's IDM vehicles do not yield, and where lanes join its neighbour
    search can make two cars (or a ring of them) each wait for the other: a car on the
    inner lane waits for the car beside it on the lane it wants to take, which waits for a
    car entering ahead of it, which waits for the first. All of them then wait for ever and
    the roundabout fills up until nothing moves. A car stopped for `deadlock_time` seconds
    whose chain of cars it waits for (front car on its lane and on its target lane) leads
    back to itself leaves the scene, which frees the others. All randomness comes from the env's `np_random`.
    """

    def __init__(self, road, config: TrafficConfig, sim: Simulation, ego: Vehicle):
        self.road = road
        self.config = config
        self.sim = sim
        self.ego = ego
        self.stopped_for: dict[int, float] = {}  # id(vehicle) -> seconds at standstill
        self._blocked_by: dict[int, list] = {}  # id(vehicle) -> the cars it waits for, during one tick

    # -- the initial population -----------------------------------------------------
    def populate(self) -> None:
        rng = self.road.np_random
        network = self.road.network
        lanes = [
            index
            for index in _placement_lanes(network)
            if _lane_near_centre(network.get_lane(index), self.config.placement_radius)
        ]
        placed = 0
        for _attempt in range(self.config.initial_vehicles * 20):
            if placed == self.config.initial_vehicles:
                break
            index = lanes[int(rng.integers(len(lanes)))]
            lane = network.get_lane(index)
            longitudinal = float(rng.uniform(0.0, lane.length))
            position = lane.position(longitudinal, 0)
            if np.linalg.norm(position) > self.config.placement_radius or not self._clear(position):
                continue
            self._add(index, longitudinal, self._destination(index, rng), rng)
            placed += 1

    # -- every tick -----------------------------------------------------------------
    def tick(self, dt: float) -> None:
        """Remove vehicles that left or crashed into each other; start new ones."""
        leaving = []
        self._blocked_by = {}  # nobody moves during this loop: each car's blockers are found once
        for vehicle in self.road.vehicles:
            if vehicle is self.ego:
                continue
            far = np.linalg.norm(vehicle.position) > self.config.despawn_distance
            if far or (vehicle.crashed and not self.ego.crashed) or self._deadlocked(vehicle, dt):
                leaving.append(vehicle)
        self._blocked_by = {}
        for vehicle in leaving:
            self.road.vehicles.remove(vehicle)
            self.stopped_for.pop(id(vehicle), None)
        if self.config.spawn_rate <= 0:
            return
        rng = self.road.np_random
        network = self.road.network
        for approach, (straight, _sine) in ENTRIES.items():
            if rng.uniform() >= self.config.spawn_rate * dt:
                continue
            lane = network.get_lane(straight)
            longitudinal = lane.length + float(np.linalg.norm(lane.position(lane.length, 0))) - self.config.spawn_distance
            if not self._clear(lane.position(longitudinal, 0)):
                continue
            destinations = [d for d in EXIT_DESTINATIONS if d != _OWN_EXIT[approach]]
            self._add(straight, longitudinal, destinations[int(rng.integers(len(destinations)))], rng)

    def _deadlocked(self, vehicle, dt: float) -> bool:
        if vehicle.speed > 0.05:
            self.stopped_for.pop(id(vehicle), None)
            return False
        waited = self.stopped_for.get(id(vehicle), 0.0) + dt
        self.stopped_for[id(vehicle)] = waited
        if waited < self.config.deadlock_time:
            return False
        # Depth-first search along "waits for": the car in front on the current lane and,
        # while changing lanes or taking an exit, on the target lane.
        stack, seen = [vehicle], set()
        while stack:
            current = stack.pop()
            for blocker in self._blockers(current):
                if blocker is vehicle:
                    return True
                if blocker is self.ego or blocker.speed > 0.05 or id(blocker) in seen:
                    continue
                seen.add(id(blocker))
                stack.append(blocker)
        return False

    def _blockers(self, vehicle) -> list:
        cache = self._blocked_by
        if id(vehicle) not in cache:
            lanes = {vehicle.lane_index, getattr(vehicle, "target_lane_index", vehicle.lane_index)}
            fronts = [self.road.neighbour_vehicles(vehicle, lane)[0] for lane in sorted(lanes)]
            cache[id(vehicle)] = [front for front in fronts if front is not None]
        return cache[id(vehicle)]

    def count_within(self, radius: float) -> int:
        """Other vehicles within `radius` metres of the roundabout's centre."""
        return sum(
            1 for v in self.road.vehicles if v is not self.ego and np.linalg.norm(v.position) <= radius
        )

    # -- helpers --------------------------------------------------------------------
    def _add(self, index, longitudinal: float, destination: str, rng) -> None:
        speed = float(rng.uniform(*self.config.speed_range))
        vehicle = self.sim.other.make_on_lane(self.road, index, longitudinal=longitudinal, speed=speed)
        vehicle.target_speed = speed
        vehicle.plan_route_to(destination)
        vehicle.randomize_behavior()
        self.road.vehicles.append(vehicle)

    def _clear(self, position: np.ndarray) -> bool:
        for vehicle in self.road.vehicles:
            limit = self.config.ego_clearance if vehicle is self.ego else self.config.clearance
            if np.linalg.norm(vehicle.position - position) < limit:
                return False
        return True

    @staticmethod
    def _destination(index, rng) -> str:
        """A random exit for a vehicle placed on lane `index`.

        On an exit road ("ex" -> "exs" -> "exr"), its own exit; on an entry road
        ("ser" -> "ses" -> "se"), any exit but the one beside it; on the circle, any exit.
        """
        _from, _to, _ = index
        if _to.endswith("xs") or _to.endswith("xr"):
            return _to[:2] + "r"
        choices = list(EXIT_DESTINATIONS)
        if _from.endswith("er") or _from.endswith("es"):
            own = _OWN_EXIT[{"s": "south", "e": "east", "n": "north", "w": "west"}[_from[0]]]
            choices.remove(own)
        return choices[int(rng.integers(len(choices)))]


def _lane_near_centre(lane, radius: float) -> bool:
    return min(np.linalg.norm(lane.position(0, 0)), np.linalg.norm(lane.position(lane.length, 0))) < radius
