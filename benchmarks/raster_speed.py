"""How fast is the bird-view? Milliseconds per frame, against highway-env's own image
observation, in the same run.

    python benchmarks/raster_speed.py [--frames 200] [--seed 0]

Ours: the task env's "birdview" observation (render at 256 x 256, INTER_AREA to 64 x 64) in
dense traffic, timed at each decision of a drive by the route follower; the ticks'
history bookkeeping is timed apart. Also the front view, and the bird-view at 256 x 256.

highway-env's: its GrayscaleObservation (pygame, offscreen) at 64 x 64 and, for the same
amount of drawing, at 256 x 256, with 1.6 (resp. 6.4) pixels per metre, the bird-view's
scale. Timed twice: on the stock roundabout-v1 with its own traffic, and pointed at our
dense scene (its viewer draws our road and vehicles), so that both draw the same scene.

Each observation is timed once per frame, right after its env's step (as in training);
times are medians over the frames (the machine may be shared); ratios compare medians.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import cv2
import gymnasium as gym
import numpy as np
import record

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import drlurban  # noqa: E402,F401
from drlurban.perception import birdview, frontview, raster  # noqa: E402
from drlurban.task.controller import RouteFollower  # noqa: E402


def timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def grayscale_observation(size: int, ppm: float):
    import highway_env  # noqa: F401  (registers its envs)

    stock = gym.make(
        "roundabout-v1",
        config={
            "observation": {
                "type": "GrayscaleObservation",
                "observation_shape": (size, size),
                "stack_size": 1,
                "weights": [0.2989, 0.5870, 0.1140],
                "scaling": ppm,
            }
        },
    )
    stock.reset(seed=0)
    return stock.unwrapped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: cv2's own)")
    record.add_argument(parser)
    args = parser.parse_args()
    with record.recording(args, "raster_speed") as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    if args.threads is not None:
        cv2.setNumThreads(args.threads)

    env = gym.make("drlurban/Roundabout-v0", scenario="dense", observation="birdview").unwrapped
    front = frontview.FrontView(env, {})
    # A second bird-view fed the same ticks, to time the history bookkeeping apart.
    shadow = birdview.BirdView(env, {})
    stock64 = grayscale_observation(64, 1.6)
    stock256 = grayscale_observation(256, 6.4)
    # The same observation classes, pointed at our scene.
    ours64 = grayscale_observation(64, 1.6)
    ours256 = grayscale_observation(256, 6.4)

    names = [
        "drlurban birdview 64x64 (render 256, INTER_AREA)",
        "drlurban birdview 256x256",
        "drlurban history bookkeeping per decision (4 ticks)",
        "drlurban front view 64x64 (render 128)",
        "highway-env GrayscaleObservation 64x64, stock roundabout-v1",
        "highway-env GrayscaleObservation 64x64, our dense scene",
        "highway-env GrayscaleObservation 256x256, stock roundabout-v1",
        "highway-env GrayscaleObservation 256x256, our dense scene",
    ]
    times = {name: [] for name in names}
    shown = []
    seed = args.seed
    follower = RouteFollower(seed=seed)
    env.reset(seed=seed)
    front.reset()
    shadow.reset()

    def bookkeeping():
        for _ in range(env.config["frame_skip"]):
            shadow.tick()

    stock_envs = (stock64, stock256)
    while len(times[names[0]]) < args.frames:
        action = follower.act(env)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
            shadow.reset()
            continue
        view = env.observation
        times[names[0]].append(timed(view.observe))
        times[names[1]].append(timed(lambda: view.render(256)))
        times[names[2]].append(timed(bookkeeping))
        times[names[3]].append(timed(front.observe))
        newest = view.window()[0]
        centres = raster.apply(view.view_affine(newest.ego, 256), newest.others[:, :2])
        shown.append(int(((centres >= 0) & (centres < 256)).all(axis=1).sum()))
        for stock in stock_envs:
            stock.step(1)
            if stock.vehicle.crashed:
                stock.reset()
        times[names[4]].append(timed(stock64.observation_type.observe))
        times[names[6]].append(timed(stock256.observation_type.observe))
        for other, name in ((ours64, names[5]), (ours256, names[7])):
            other.road = env.road
            other.controlled_vehicles = [env.ego]
            times[name].append(timed(other.observation_type.observe))

    print(
        f"{args.frames} frames of dense traffic (seeds {args.seed}-{seed}), {np.mean(shown):.1f} other vehicles"
        f" in the bird-view on average; cv2 threads: {cv2.getNumThreads()}"
    )
    medians = {}
    for name in names:
        values = np.array(times[name]) * 1e3
        medians[name] = float(np.median(values))
        print(f"  {name:64s} median {medians[name]:7.3f} ms   mean {values.mean():7.3f} ms")
    for ours, theirs in ((names[0], names[5]), (names[0], names[4]), (names[1], names[7])):
        print(f"  ratio {theirs.split(',')[0].replace('highway-env ', '')} / {ours.split(' (')[0]}"
              f" [{theirs.split(', ')[1]}]: {medians[theirs] / medians[ours]:.1f}x")
    run.headline(f"bird-view 64 x 64 {medians[names[0]]:.2f} ms a frame (median), highway-env's GrayscaleObservation "
                 f"64 x 64 {medians[names[5]]:.2f} ms on our dense scene ({medians[names[5]] / medians[names[0]]:.0f}x) and "
                 f"{medians[names[4]]:.2f} ms on stock roundabout-v1 ({medians[names[4]] / medians[names[0]]:.0f}x); "
                 f"at 256 x 256 {medians[names[1]]:.2f} ms against {medians[names[7]]:.2f} ms; "
                 f"front view {medians[names[3]]:.2f} ms")


if __name__ == "__main__":
    main()
