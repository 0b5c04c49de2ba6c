"""`python -m drlurban demo`: one episode on the roundabout, printed and saved as a GIF.

The driver is the shipped SAC agent (data/results/sac-dense-s0, trained by
`python -m drlurban reproduce`) when it is there, else the scripted route follower
(drlurban.task.controller); `--driver` chooses.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from drlurban.task.controller import RouteFollower
from drlurban.task.route import CHECKPOINTS

SHIPPED_AGENT = Path(__file__).resolve().parents[2] / "data" / "results" / "sac-dense-s0"


def add_parser(commands) -> None:
    p = commands.add_parser("demo", help="drive one episode and save it as a GIF")
    p.add_argument("--scenario", default="dense", choices=["empty", "dense"])
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    p.add_argument("--fps", type=int, default=10)
    p.add_argument("--driver", default="auto",
                   help="'follower', 'agent' (the shipped SAC agent), a run folder or model.pt; "
                        "default auto: the shipped agent if present")
    p.set_defaults(func=run)


def resolve_driver(driver: str) -> Path | None:
    """None for the route follower, else the agent's run folder or model file."""
    if driver == "follower" or (driver == "auto" and not (SHIPPED_AGENT / "model.pt").is_file()):
        return None
    path = SHIPPED_AGENT if driver in ("auto", "agent") else Path(driver)
    if not path.exists():
        raise SystemExit(f"no agent at {path}; accepted --driver values: follower, agent, a run folder or a model.pt")
    return path


def run_episode(scenario: str = "dense", seed: int = 0, agent_path: Path | None = None, max_decisions: int | None = None):
    """Frames (RGB arrays), the last info and the return of one episode (or of its first
    `max_decisions` decisions). An agent drives on one torch thread, as in the evaluation
    that the results table counts (see drlurban.agents.evaluation on threads), so that an episode
    seed drives here the episode it drove there."""
    if agent_path is None:
        return _run_episode(scenario, seed, None, max_decisions)
    from drlurban.agents.evaluation import torch_threads

    with torch_threads(1):
        return _run_episode(scenario, seed, agent_path, max_decisions)


def _run_episode(scenario, seed, agent_path, max_decisions):
    kwargs = {"scenario": scenario, "render_mode": "rgb_array"}
    if agent_path is not None:
        from drlurban.agents.algorithms import load
        from drlurban.agents.envs import check_encoder, recorded_env_kwargs

        agent = load(agent_path)
        folder = agent_path if agent_path.is_dir() else agent_path.parent
        settings = json.loads((folder / "config.json").read_text())
        kwargs.update({k: v for k, v in recorded_env_kwargs(settings).items() if k != "scenario"})
        env = gym.make("drlurban/Roundabout-v0", **kwargs)
        check_encoder(settings.get("encoder_sha256"), env, str(agent_path))
        obs, _ = env.reset(seed=seed)
        policy = lambda: agent.act(obs, deterministic=True)  # noqa: E731
    else:
        env = gym.make("drlurban/Roundabout-v0", **kwargs)
        env.reset(seed=seed)
        controller = RouteFollower(seed=seed)
        policy = lambda: controller.act(env)  # noqa: E731
    frames = [env.render()]
    total = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy())
        total += reward
        frames.append(env.render())
        if terminated or truncated or (max_decisions is not None and len(frames) > max_decisions):
            break
    env.close()
    return frames, info, total


def replay_verdict(recorded, frames, info: dict, total: float, run: Path | None = None) -> str:
    """Whether a replay (`run_episode`'s frames, last info and return) drove the recorded
    test episode `recorded` (a row of an episodes.csv) of the run folder `run`: the same
    length, ending and return. Only the number of `frames` is read (the first is before any
    decision), so a replay drawn otherwise can pass `range(decisions + 1)`.

    On one torch thread an agent scored in float32 repeats its test episodes exactly on a CPU
    that rounds float32 sums as the one that scored it did. Another CPU (another vector
    width, other BLAS kernels) rounds the encoder's and the networks' sums otherwise in their
    last bits; the closed loop of driving grows that, and the same start can end otherwise.
    A run scored in float64 (`drlurban.agents.evaluation.scored_in_float64`) repeats them on
    any x86-64 CPU where numpy's AVX-512 loops are off, as `import drlurban` before numpy
    leaves them (drlurban.sim.numpy_loops). A replay cut short (`max_decisions`) gets no
    verdict."""
    length = len(frames) - 1
    if not info.get("termination") and length < int(recorded["length"]):
        return f"only the first {length} decisions replayed: no verdict on the whole episode"
    same = (length == int(recorded["length"]) and info.get("termination") == recorded["termination"]
            and abs(total - float(recorded["return"])) <= 1e-9 * max(1.0, abs(float(recorded["return"]))))
    if same:
        return "the replay is the recorded episode: the same length, return and ending"
    from drlurban.agents.evaluation import scored_in_float64
    from drlurban.sim.numpy_loops import REPLAY_ADVICE, avx512_loops_active

    differs = f"the replay is not the recorded episode ({length} decisions against {int(recorded['length'])})"
    if run is not None and scored_in_float64(run):
        if avx512_loops_active():
            return f"{differs}: {REPLAY_ADVICE}"
        return (f"{differs}, though {Path(run).name} drives in float64, whose episodes repeat on any x86-64 CPU: the "
                "code or the files have changed since it was scored")
    return (f"{differs}, as on a CPU that rounds float32 sums otherwise than the one that scored the agent, or with "
            "numpy's float64 functions computed otherwise (drlurban.sim.numpy_loops): the last bits of the encoder's, "
            "the networks' or the simulation's sums differ, and the drive grows them; the table counts the recorded "
            "episodes")


def save_gif(frames: list[np.ndarray], path: Path, fps: int) -> None:
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def animation(frames: list[np.ndarray], every: int = 2, interval_ms: int = 200, size: float = 5.0):
    """An episode's frames as a matplotlib animation (every `every`-th frame, titled by its
    decision), for a notebook: `IPython.display.HTML(animation(frames).to_jshtml())`. The
    figure is closed, so only the animation is shown."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    if every < 1:
        raise ValueError(f"every must be a positive number of frames, got {every!r}")
    fig, ax = plt.subplots(figsize=(size, size))
    shown = ax.imshow(frames[0])
    ax.axis("off")

    def draw(i):
        shown.set_data(frames[i])
        ax.set_title(f"decision {i}")
        return [shown]

    movie = FuncAnimation(fig, draw, frames=range(0, len(frames), every), interval=interval_ms, blit=False)
    plt.close(fig)
    return movie


def run(args) -> int:
    agent_path = resolve_driver(args.driver)
    driver = "route follower" if agent_path is None else f"agent {agent_path}"
    frames, info, total = run_episode(args.scenario, args.seed, agent_path)
    print(f"{driver}, scenario {args.scenario}, seed {args.seed}: {len(frames) - 1} decisions, return {total:.1f}")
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
