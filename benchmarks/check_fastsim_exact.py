"""Check that the task env gives the same episodes with fast_sim=True as with stock highway-env.

For each scene (no traffic, about 15 and about 30 other vehicles) and each action style
(continuous and discrete), run episodes in both simulations side by side from the same seed,
with the same policy (the route follower with noise, so that the ego drives into the traffic,
wanders and sometimes crashes), and compare with == at every decision: the observation, the
reward, terminated, truncated, the info dict, and every vehicle's position, heading, speed,
lane index and crashed flag.

    python benchmarks/check_fastsim_exact.py [--episodes 20] [--max-steps 100]

Exits with status 1 if any compared value differs.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import record

from drlurban.task.controller import RouteFollower
from drlurban.task.env import RoundaboutTask

#: name -> (scenario, traffic overrides)
SCENES = {
    "empty": ("empty", {}),
    "~15 vehicles": ("dense", {}),
    "~30 vehicles": (
        "dense",
        {"initial_vehicles": 36, "spawn_rate": 1.0, "clearance": 8.0, "placement_radius": 95.0},
    ),
}
STYLES = ("continuous", "discrete")


def vehicle_states(env) -> list[tuple]:
    return [
        (v.position.tobytes(), v.heading, v.speed, v.lane_index, v.crashed)
        for v in env.road.vehicles
    ]


def decision(env, policy: RouteFollower, style: str):
    return policy.act(env) if style == "continuous" else policy.act_discrete(env)


def compare_episode(scene: str, style: str, seed: int, max_steps: int) -> dict:
    """One episode in both simulations; the first difference found, if any, and counts."""
    scenario, traffic = SCENES[scene]
    config = {"traffic": traffic, "max_steps": max_steps}
    envs = {
        fast: RoundaboutTask(scenario=scenario, action_type=style, config={**config, "fast_sim": fast})
        for fast in (False, True)
    }
    policies = {fast: RouteFollower(noise=0.3, seed=seed) for fast in envs}
    outcome = {"steps": 0, "ticks": 0, "vehicles": 0, "difference": None, "termination": None}
    first = [envs[fast].reset(seed=seed) for fast in (False, True)]
    if not _same_reset(*first) or vehicle_states(envs[False]) != vehicle_states(envs[True]):
        outcome["difference"] = "reset"
        return outcome
    while True:
        actions = {fast: decision(envs[fast], policies[fast], style) for fast in envs}
        if not np.array_equal(actions[False], actions[True]):
            outcome["difference"] = f"step {outcome['steps']}: policy actions"
            return outcome
        results = {fast: envs[fast].step(actions[fast]) for fast in envs}
        outcome["steps"] += 1
        outcome["ticks"] = envs[False].ticks
        outcome["vehicles"] += len(envs[False].road.vehicles) - 1
        what = _difference(results[False], results[True])
        if what is None and vehicle_states(envs[False]) != vehicle_states(envs[True]):
            what = "vehicle states"
        if what is not None:
            outcome["difference"] = f"step {outcome['steps']}: {what}"
            return outcome
        _, _, terminated, truncated, info = results[False]
        if terminated or truncated:
            outcome["termination"] = info["termination"]
            return outcome


def _same_reset(a, b) -> bool:
    (obs_a, info_a), (obs_b, info_b) = a, b
    return obs_a.tobytes() == obs_b.tobytes() and info_a == info_b


def _difference(a, b) -> str | None:
    names = ("observation", "reward", "terminated", "truncated", "info")
    for name, x, y in zip(names, a, b):
        same = x.tobytes() == y.tobytes() if isinstance(x, np.ndarray) else x == y
        if not same:
            return name
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=100, help="decisions per episode at most")
    parser.add_argument("--first-seed", type=int, default=0)
    record.add_argument(parser)
    args = parser.parse_args()
    with record.recording(args, "check_fastsim_exact") as run:
        return compare(args, run)


def compare(args: argparse.Namespace, run: record.Run) -> int:
    print(f"{args.episodes} episodes per scene and action style, at most {args.max_steps} decisions each")
    header = (
        f"{'scene':>13} {'actions':>10} | {'episodes':>8} {'decisions':>9} {'ticks':>6} "
        f"{'vehicles':>8} | {'terminations':<42} | identical"
    )
    print(header)
    print("-" * len(header))
    failures = 0
    episodes = 0
    start = time.perf_counter()
    for scene in SCENES:
        for style in STYLES:
            outcomes = [
                compare_episode(scene, style, seed, args.max_steps)
                for seed in range(args.first_seed, args.first_seed + args.episodes)
            ]
            steps = sum(o["steps"] for o in outcomes)
            ticks = sum(o["ticks"] for o in outcomes)
            vehicles = sum(o["vehicles"] for o in outcomes) / max(steps, 1)
            ends: dict[str, int] = {}
            for o in outcomes:
                ends[str(o["termination"])] = ends.get(str(o["termination"]), 0) + 1
            ends_text = ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
            bad = [o for o in outcomes if o["difference"] is not None]
            failures += len(bad)
            episodes += len(outcomes)
            print(
                f"{scene:>13} {style:>10} | {len(outcomes):>8} {steps:>9} {ticks:>6} {vehicles:>8.1f} | "
                f"{ends_text:<42} | {'yes' if not bad else 'NO: ' + bad[0]['difference']}"
            )
    print(f"all episodes identical: {'yes' if failures == 0 else f'NO ({failures} episodes differ)'}"
          f" ({time.perf_counter() - start:.0f} s)")
    run.headline(f"{episodes} task episodes (at most {args.max_steps} decisions each) in the fast and the stock "
                 f"simulation: {'every observation, reward, termination and info equal (==)' if failures == 0 else f'{failures} differ'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
