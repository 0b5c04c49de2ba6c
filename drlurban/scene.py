"""The highway-env scene: the roundabout's road network, the ego vehicle and the traffic.

This is the first stage of the data flow (scene -> task -> bird-view -> encoder -> agent).
The road is highway-env's own roundabout (`roundabout-v1`: a circle of radius 20 m with two
lanes, four entries and four exits), built by highway-env's code so that every lane is the
stock one. The traffic is ours: the paper's "dense" scenario keeps vehicles entering from all
four approaches throughout the episode, each choosing a random exit and slowing down behind
the vehicle in front (highway-env's IDM vehicles).

The classes that simulate the scene are chosen through a `Simulation` record, so that an
accelerated implementation can stand in for the stock one without changing this file.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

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


class EgoVehicle(Vehicle):
    """highway-env's kinematic bicycle, steered and accelerated by the agent itself.

    Action: {"acceleration": m/s^2, "steering": front-wheel angle in rad}. Braking stops
    the car and never drives it backwards (as a brake pedal in CARLA).
    """

    MIN_SPEED = 0.0
    MAX_SPEED = 20.0

    def step(self, dt: float) -> None:
        self.clip_actions()
        # A brake pedal stops the car; it does not reverse it.
        self.action["acceleration"] = max(self.action["acceleration"], -self.speed / dt)
        super().step(dt)


@dataclass(frozen=True)
class Simulation:
    """The classes that simulate a scene.

    `network` and `road` subclass highway-env's `RoadNetwork` and `Road`; `ego` subclasses
    `EgoVehicle`; `other` subclasses highway-env's `IDMVehicle`. The stock record uses
    highway-env's classes unchanged.
    """

    name: str
    network: type
    road: type
    ego: type
    other: type


STOCK = Simulation("stock", RoadNetwork, Road, EgoVehicle, IDMVehicle)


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
