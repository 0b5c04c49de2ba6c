"""The fast simulation reproduces stock highway-env to the bit, and changes nothing else."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork

from drlurban.sim import lockstep as simcheck
from drlurban.task.env import RoundaboutTask
from drlurban.sim.fast import FAST, FastEgoVehicle, FastTrafficVehicle, FastRoad
from drlurban.sim.fast_lanes import LaneTable, LaneView
from drlurban.sim.fast_vehicles import clip
from drlurban.sim.scene import STOCK, Simulation, build_network


@pytest.fixture(scope="module")
def network():
    return build_network(RoadNetwork)


def _probe_positions(network, rng, count: int) -> np.ndarray:
    """Positions all over the map, on and near the lanes, at their ends and far away."""
    lanes = network.lanes_list()
    points = [rng.uniform(-200.0, 200.0, size=(count, 2))]
    for lane in lanes:
        s = rng.uniform(-10.0, lane.length + 10.0, size=count // 8)
        r = rng.uniform(-8.0, 8.0, size=count // 8)
        points.append(np.array([lane.position(a, b) for a, b in zip(s, r)]))
        # Lane ends, where consecutive lanes tie on distance, and the on-lane margin (3 m).
        ends = [lane.position(0.0, 0.0), lane.position(lane.length, 0.0)]
        edges = [lane.position(a, b) for a in rng.uniform(0, lane.length, 4) for b in (-3.0, 3.0)]
        points.append(np.array(ends + edges))
    points.append(np.array([[0.0, 0.0], [-30.0, 0.0], [-0.0, 25.0], [1e-9, -22.0]]))
    return np.concatenate(points)


def test_lane_view_coordinates_are_the_lanes_own(network):
    rng = np.random.default_rng(1)
    positions = _probe_positions(network, rng, 400)
    table = LaneTable(network.graph)
    view = LaneView(table, positions)
    on_lane = view.on_lane()
    for col, lane in enumerate(table.lanes):
        for row, position in enumerate(positions):
            s, r = lane.local_coordinates(position)
            assert view.coordinates(row, col) == (s, r)
            assert bool(on_lane[row, col]) == bool(lane.on_lane(position, s, r, margin=1))
            assert table.heading_at(col, s) == lane.heading_at(s)


def test_closest_lane_is_stock_argmin(network):
    rng = np.random.default_rng(2)
    positions = _probe_positions(network, rng, 400)
    table = LaneTable(network.graph)
    view = LaneView(table, positions)
    n = len(positions)
    lane_headings = [table.lanes[k].heading_at(0.0) for k in rng.integers(len(table.lanes), size=n)]
    headings = np.where(rng.uniform(size=n) < 0.5, lane_headings, rng.uniform(-4, 4, n))
    cols = view.closest_lanes(list(range(len(positions))), headings.tolist())
    for position, heading, col in zip(positions, headings, cols):
        assert table.indexes[col] == network.get_closest_lane_index(position, heading)


def test_clip_is_numpy_clip():
    values = [-0.0, 0.0, -1.0, 1.0, 0.5, -2.0, 2.0, float("nan"), float("inf"), -float("inf")]
    for x in values:
        for low, high in [(0, 1), (-1, 0), (-0.0, 0.0), (-1.0, 1.0), (0.0, 0.0)]:
            expected, got = np.clip(x, low, high), clip(x, low, high)
            assert (np.isnan(expected) and np.isnan(got)) or (
                expected == got and np.signbit(expected) == np.signbit(got)
            ), (x, low, high)


def test_batched_dot_products_round_as_np_dot():
    # The lane coordinates rely on np.vecdot giving np.dot's bits for 2-vectors.
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2000, 2)) * 100, rng.normal(size=(2000, 2))
    assert np.vecdot(a, b).tolist() == [float(np.dot(x, y)) for x, y in zip(a, b)]
    assert np.sqrt(np.vecdot(a, a)).tolist() == [float(np.linalg.norm(x)) for x in a]


def test_neighbour_vehicles_are_stock(network):
    scene = simcheck.make_scene(FAST, seed=4, vehicles=30)
    road = scene.road
    for _ in range(30):
        simcheck.tick(scene, FAST, (0.0, 0.0), refresh=False)
    road.freeze()
    checked = 0
    for vehicle in road.vehicles:
        for lane_index in [vehicle.lane_index, *road.network.side_lanes(vehicle.lane_index)]:
            fast = road.neighbour_vehicles(vehicle, lane_index)
            stock = Road.neighbour_vehicles(road, vehicle, lane_index)
            assert fast[0] is stock[0] and fast[1] is stock[1]
            checked += fast[0] is not None
    assert checked > 10


@pytest.mark.parametrize(
    "seed, vehicles, ticks, style",
    [(0, 30, 80, "follower"), (1, 15, 120, "continuous"), (2, 15, 120, "discrete"), (3, 5, 150, "follower")],
)
def test_lockstep_trajectories_are_identical(seed, vehicles, ticks, style):
    result = simcheck.compare(STOCK, FAST, seed, vehicles, ticks, style)
    assert result.identical, result.first_mismatch
    assert result.ticks == ticks


def test_lockstep_covers_crashes_and_lane_changes():
    results = [simcheck.compare(STOCK, FAST, seed, 30, 60, "follower") for seed in (13,)]
    assert all(r.identical for r in results), [r.first_mismatch for r in results]
    assert sum(r.crashes for r in results) > 0
    assert sum(r.lane_changes for r in results) > 0


def test_fallback_without_the_fast_network_is_stock():
    mixed = Simulation("mixed", RoadNetwork, FastRoad, FastEgoVehicle, FastTrafficVehicle)
    result = simcheck.compare(STOCK, mixed, seed=7, vehicles=10, ticks=40)
    assert result.identical, result.first_mismatch


def _env_trace(fast: bool, seed: int, action_type: str, steps: int) -> list:
    env = RoundaboutTask(scenario="dense", action_type=action_type, config={"fast_sim": fast})
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [(obs.tobytes(), info)]
    for _ in range(steps):
        if action_type == "continuous":
            action = rng.uniform(-1.0, 1.0, 2) * (1.0, 0.2)
        else:
            action = int(rng.choice([1, 3, 4, 5, 7]))
        obs, reward, terminated, truncated, info = env.step(action)
        states = [
            (v.position.tobytes(), v.heading, v.speed, v.lane_index, v.crashed)
            for v in env.road.vehicles
        ]
        trace.append((obs.tobytes(), reward, terminated, truncated, info, states))
        if terminated or truncated:
            break
    return trace


@pytest.mark.parametrize("action_type", ["continuous", "discrete"])
def test_env_fast_sim_gives_the_stock_episode(action_type):
    assert RoundaboutTask(config={"fast_sim": False}).sim is STOCK
    assert RoundaboutTask().sim is FAST  # the default
    assert _env_trace(True, 11, action_type, 40) == _env_trace(False, 11, action_type, 40)


def test_importing_drlurban_leaves_highway_env_untouched():
    script = textwrap.dedent(
        """
        import gymnasium, highway_env
        from highway_env import utils
        from highway_env.road import lane, road
        from highway_env.vehicle import behavior, controller, kinematics, objects

        def snapshot():
            classes = [road.Road, road.RoadNetwork, lane.AbstractLane, lane.StraightLane,
                       lane.SineLane, lane.CircularLane, objects.RoadObject, kinematics.Vehicle,
                       controller.ControlledVehicle, controller.MDPVehicle, behavior.IDMVehicle]
            state = {c.__qualname__: dict(vars(c)) for c in classes}
            state["utils"] = dict(vars(utils))
            return state

        before = snapshot()
        import drlurban, drlurban.task.env, drlurban.sim.fast
        env = gymnasium.make("drlurban/Roundabout-v0")
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert snapshot() == before
        stock = gymnasium.make("roundabout-v0")
        stock.reset(seed=0)
        stock.step(0)
        assert type(stock.unwrapped.road) is road.Road
        assert type(stock.unwrapped.road.network) is road.RoadNetwork
        assert all(type(v).__module__.startswith("highway_env") for v in stock.unwrapped.road.vehicles)
        print("untouched")
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "untouched" in out.stdout


def test_pairs_left_out_are_those_highway_env_ignores():
    from drlurban.sim.fast_collisions import clearly_apart, close_pairs

    road = simcheck.make_scene(FAST, seed=8, vehicles=0).road
    rng = np.random.default_rng(8)
    skipped = 0
    for _ in range(3000):
        a, b = (FastTrafficVehicle(road, rng.uniform(-1, 1, 2) * s, rng.uniform(-4, 4), rng.uniform(0, 10))
                for s in (0.0, 7.0))
        intersecting, will_intersect, _ = a._is_colliding(b, 0.1)
        if clearly_apart(a, b, 0.1):
            skipped += 1
            assert not intersecting and not will_intersect
        positions = np.array([a.position, b.position])
        diagonals = np.array([a.diagonal, b.diagonal])
        speeds = np.array([a.speed, b.speed])
        pre_check = np.linalg.norm(b.position - a.position) > (a.diagonal + b.diagonal) / 2 + a.speed * 0.1
        assert list(close_pairs(positions, diagonals, speeds, 0.1)) == ([] if pre_check else [(0, 1)])
    assert 500 < skipped < 2900


def test_copied_scenes_go_on_identically():
    # highway-env deep-copies vehicles (and with them the road) to predict trajectories.
    import copy
    import pickle

    scenes = {sim.name: simcheck.make_scene(sim, seed=9, vehicles=15) for sim in (STOCK, FAST)}
    for t in range(20):
        for sim in (STOCK, FAST):
            simcheck.tick(scenes[sim.name], sim, (1.0, 0.05), refresh=t % 10 == 9)
    copies = {
        "stock": copy.deepcopy(scenes["stock"]),
        "fast": copy.deepcopy(scenes["fast"]),
        "pickled": pickle.loads(pickle.dumps(scenes["fast"])),
    }
    for t in range(30):
        for name, scene in copies.items():
            simcheck.tick(scene, STOCK if name == "stock" else FAST, (-1.0, -0.05), refresh=t % 10 == 9)
        states = [simcheck.road_state(scene.road) for scene in copies.values()]
        assert states[0] == states[1] == states[2]


@pytest.mark.parametrize("connected", [True, False])
def test_objects_on_the_road_and_unconnected_search(connected):
    from highway_env.vehicle.objects import Landmark, Obstacle

    scenes = {sim.name: simcheck.make_scene(sim, seed=10, vehicles=15) for sim in (STOCK, FAST)}
    for scene in scenes.values():
        road = scene.road
        road.neighbour_vehicles_connected_lanes = connected
        for cls, lane_index, s in ((Obstacle, ("se", "ex", 0), 5.0), (Landmark, ("ex", "ee", 1), 8.0)):
            road.objects.append(cls.make_on_lane(road, lane_index, s, 0.0))
    for t in range(60):
        for sim in (STOCK, FAST):
            simcheck.tick(scenes[sim.name], sim, (0.5, 0.0), refresh=t % 10 == 9)
        assert simcheck.road_state(scenes["stock"].road) == simcheck.road_state(scenes["fast"].road)
