"""Speed of the fast simulation against stock highway-env on dense roundabout traffic.

Both simulations run the same scenes (same seeds, same ego decisions) in the same process,
interleaved decision by decision, so that another process loading the CPU slows both alike
and their ratio stays meaningful. Every tick's state of every vehicle is compared with ==.

    python benchmarks/sim_speed.py [--counts 5 15 30] [--seeds 5] [--ticks 300]

Prints, per traffic density, simulation ticks/s and decisions/s (one decision = 4 ticks, the
paper's frame skip) of each simulation, the median fast/stock ratio over the seeds (min-max
in brackets) and whether every compared step was identical.
"""

from __future__ import annotations

import argparse
import statistics
import time

import record

from drlurban.sim import lockstep as simcheck
from drlurban.sim.fast import FAST
from drlurban.sim.scene import STOCK


def run_pair(seed: int, count: int, ticks: int, style: str) -> dict:
    """Time one scene in both simulations, alternating every decision; compare each tick."""
    scenes = {sim.name: simcheck.make_scene(sim, seed, count) for sim in (STOCK, FAST)}
    elapsed = {STOCK.name: 0.0, FAST.name: 0.0}
    identical = simcheck.road_state(scenes["stock"].road) == simcheck.road_state(
        scenes["fast"].road
    )
    vehicles = 0
    for t0 in range(0, ticks, simcheck.FRAME_SKIP):
        states = {}
        for sim in (STOCK, FAST) if (t0 // simcheck.FRAME_SKIP) % 2 == 0 else (FAST, STOCK):
            scene = scenes[sim.name]
            decision = simcheck.ego_action(style, scene.rng, scene.ego)
            trace = []
            for t in range(t0, t0 + simcheck.FRAME_SKIP):
                start = time.perf_counter()
                simcheck.tick(scene, sim, decision, refresh=t % 10 == 9)
                elapsed[sim.name] += time.perf_counter() - start
                trace.append(simcheck.road_state(scene.road))
            states[sim.name] = trace
        identical &= states["stock"] == states["fast"]
        vehicles += len(scenes["stock"].road.vehicles)
    return {
        "stock": elapsed["stock"],
        "fast": elapsed["fast"],
        "identical": identical,
        "vehicles": vehicles / (ticks // simcheck.FRAME_SKIP),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[5, 15, 30])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--style", default="follower", choices=simcheck.ACTION_STYLES)
    record.add_argument(parser)
    args = parser.parse_args()
    with record.recording(args, "sim_speed") as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    ticks = args.ticks - args.ticks % simcheck.FRAME_SKIP
    print(f"{args.seeds} seeds x {ticks} ticks per density, ego actions: {args.style}")
    header = (
        f"{'NPCs':>4} {'vehicles':>8} | {'stock ticks/s':>13} {'decisions/s':>11} | "
        f"{'fast ticks/s':>12} {'decisions/s':>11} | {'ratio median [min-max]':>22} | identical"
    )
    print(header)
    print("-" * len(header))
    all_identical = True
    speedups = []
    for count in args.counts:
        runs = [run_pair(seed, count, ticks, args.style) for seed in range(args.seeds)]
        stock = sum(r["stock"] for r in runs)
        fast = sum(r["fast"] for r in runs)
        total = ticks * len(runs)
        ratios = [r["stock"] / r["fast"] for r in runs]
        identical = all(r["identical"] for r in runs)
        all_identical &= identical
        vehicles = statistics.mean(r["vehicles"] for r in runs)
        speedups.append(f"{statistics.median(ratios):.1f}x with {count} other vehicles")
        print(
            f"{count:>4} {vehicles:>8.1f} | {total / stock:>13.1f} "
            f"{total / stock / simcheck.FRAME_SKIP:>11.1f} | {total / fast:>12.1f} "
            f"{total / fast / simcheck.FRAME_SKIP:>11.1f} | "
            f"{statistics.median(ratios):>6.2f}x [{min(ratios):.2f}-{max(ratios):.2f}]"
            f"{'':>7} | {'yes' if identical else 'NO'}"
        )
    print(f"every compared step identical: {'yes' if all_identical else 'NO'}")
    run.headline(f"the fast simulation against stock highway-env, median over {args.seeds} seeds: "
                 f"{', '.join(speedups)}; every compared tick "
                 f"{'identical (==)' if all_identical else 'NOT identical'}")


if __name__ == "__main__":
    main()
