"""The scene is highway-env's roundabout, lane for lane; the route runs on its road."""

import gymnasium as gym
import highway_env  # noqa: F401
import numpy as np

from drlurban.sim.roadmap import RoadMap
from drlurban.task.route import CHECKPOINTS, Route
from drlurban.sim.scene import build_network


def lanes(network):
    return {
        (f, t, i): lane
        for f, successors in network.graph.items()
        for t, group in successors.items()
        for i, lane in enumerate(group)
    }


def test_network_is_lane_for_lane_the_stock_roundabout():
    stock = gym.make("roundabout-v1").unwrapped
    stock.reset(seed=0)
    ours, theirs = lanes(build_network()), lanes(stock.road.network)
    assert ours.keys() == theirs.keys()
    for index, lane in ours.items():
        other = theirs[index]
        assert type(lane) is type(other)
        for s in np.linspace(0.0, lane.length, 7):
            for lateral in (-2.0, 0.0, 2.0):
                assert np.array_equal(lane.position(s, lateral), other.position(s, lateral))
        assert lane.length == other.length and lane.width_at(0) == other.width_at(0)


def test_route_stays_on_the_road_and_orders_its_checkpoints():
    network = build_network()
    route = Route(network, start_longitudinal=110.0)
    roadmap = RoadMap.from_network(network)
    assert all(roadmap.on_road(p) for p in route.points)
    assert np.all(np.diff(route.checkpoint_s) > 10.0)
    assert len(route.checkpoint_s) == len(CHECKPOINTS)
    # The goal point is 50 m west of the centre on the west exit road.
    assert np.allclose(route.checkpoint_positions[-1], (-50.0, -2.0))
    # On the circle the route runs on the outer lane (radius 24 m), within 0.15 m.
    on_circle = (route.s > route.checkpoint_s[0] + 5) & (route.s < route.checkpoint_s[2] + 5)
    radius = np.hypot(*route.points[on_circle].T)
    assert np.all(np.abs(radius - 24.0) < 0.15)


def test_route_projection_signs_and_window():
    route = Route(build_network(), start_longitudinal=110.0)
    # The start heads north (-y): east of the route is to the driver's right.
    right = route.project((3.0, 60.0))
    left = route.project((1.0, 60.0))
    assert right.lateral > 0 > left.lateral
    assert right.progress == np.float64(10.0) or abs(right.progress - 10.0) < 1e-9
    # With a hint near the start, a point on the exit road is not mistaken for progress.
    far = route.project((-45.0, -2.0), hint=10.0)
    assert far.progress < 40.0
