"""`python -m drlurban demo`: one episode on the roundabout, printed and saved as a GIF.

The driver is the scripted route follower (drlurban.controller) until a trained agent is
shipped in data/.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import drlurban  # noqa: F401  (registers the env)
from drlurban.controller import RouteFollower
from drlurban.route import CHECKPOINTS


def add_parser(commands) -> None:
    p = commands.add_parser("demo", help="drive one episode and save it as a GIF")
    p.add_argument("--scenario", default="dense", choices=["empty", "dense"])
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    p.add_argument("--fps", type=int, default=10)
    p.set_defaults(func=run)


def run_episode(scenario: str = "dense", seed: int = 0):
    """Frames (RGB arrays) and the last info of one route-follower episode."""
    env = gym.make("drlurban/Roundabout-v0", scenario=scenario, render_mode="rgb_array")
    env.reset(seed=seed)
    controller = RouteFollower(seed=seed)
    frames = [env.render()]
    total = 0.0
    while True:
        _, reward, terminated, truncated, info = env.step(controller.act(env))
        total += reward
        frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    return frames, info, total


def save_gif(frames: list[np.ndarray], path: Path, fps: int) -> None:
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def run(args) -> int:
    frames, info, total = run_episode(args.scenario, args.seed)
    print(f"scenario {args.scenario}, seed {args.seed}: {len(frames) - 1} decisions, return {total:.1f}")
    print(f"ended by: {info['termination']}")
    for name in CHECKPOINTS:
        step = info["checkpoint_steps"].get(name)
        print(f"  {name:13s} {'reached at decision ' + str(step) if step else 'not reached'}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{args.scenario}-seed{args.seed}.gif"
    if path.exists():
        print(f"replacing the earlier demo output {path}")
    save_gif(frames, path, args.fps)
    print(f"saved {path}")
    return 0
