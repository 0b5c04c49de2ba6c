"""What does float64 cost a greedy decision? The VAE encoder's latent of one bird-view and a
greedy action of each agent, in float64 (the setting `precision="float64"`) against float32,
timed in the same run.

    python benchmarks/greedy_precision_speed.py [--repeats 15] [--calls 200] [--threads 1]

Each timed piece is what a decision of an evaluation computes: `Encoder.encode` of a real
bird-view (the latent observation's encoder, in its own dtype) and `agent.act(obs,
deterministic=True)` of an untrained SAC, TD3 and DDQN on the latent (DDPG's greedy action
encodes the front view itself, so it is timed whole). The float32 and float64 versions are
timed interleaved (`--repeats` rounds of `--calls` calls each), so that other load on the
machine falls on both alike; each prints its median time a call and the ratio float64 /
float32 of the medians. The simulator's ticks and the rasterizer, the rest of a decision,
are the same in both.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

import record

import drlurban  # noqa: F401  (registers the env)
from drlurban.agents.algorithms import ALGOS, make_config
from drlurban.agents.envs import env_factory, prepare
from drlurban.vae.model import DEFAULT_WEIGHTS, Encoder, load_weights


def timed(call, calls: int) -> float:
    started = time.perf_counter()
    for _ in range(calls):
        call()
    return (time.perf_counter() - started) / calls


def pieces():
    """(name, float32 call, float64 call) of each timed piece."""
    env = gym.make("drlurban/Roundabout-v0", scenario="dense", observation="birdview")
    image, _ = env.reset(seed=0)
    encoders = {p: Encoder(load_weights(DEFAULT_WEIGHTS)).to(getattr(torch, p)) for p in ("float32", "float64")}
    yield "encoder (one bird-view)", lambda: encoders["float32"].encode(image), lambda: encoders["float64"].encode(image)
    for algo, observation, action_type in (("sac", "latent", "continuous"), ("td3", "latent", "continuous"),
                                           ("ddqn", "latent", "discrete"), ("ddpg", "front", "continuous")):
        env = prepare(env_factory("drlurban/Roundabout-v0", {"observation": observation, "action_type": action_type})())
        obs, _ = env.reset(seed=0)
        agents = {p: ALGOS[algo](env.observation_space, env.action_space, make_config(algo, {"precision": p}), seed=0)
                  for p in ("float32", "float64")}
        yield (f"{algo} greedy action", lambda a=agents["float32"], o=obs: a.act(o, deterministic=True),
               lambda a=agents["float64"], o=obs: a.act(o, deterministic=True))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    record.add_argument(parser)
    args = parser.parse_args(argv)
    with record.recording(args, "greedy_precision_speed", argv=argv) as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), CPU capability {torch.backends.cpu.get_cpu_capability()}; "
          f"median of {args.repeats} rounds of {args.calls} calls")
    costs = []
    for name, single, double in pieces():
        single(), double()  # the float64 copy of an agent's network is made at its first greedy action
        times = {"float32": [], "float64": []}
        for _ in range(args.repeats):
            times["float32"].append(timed(single, args.calls))
            times["float64"].append(timed(double, args.calls))
        t32, t64 = (statistics.median(times[p]) for p in ("float32", "float64"))
        print(f"{name:26s} float32 {t32 * 1e3:7.3f} ms  float64 {t64 * 1e3:7.3f} ms  ratio {t64 / t32:5.2f}x"
              f"  (+{(t64 - t32) * 1e3:.3f} ms a call)")
        costs.append(f"{name} {t64 / t32:.2f}x (+{(t64 - t32) * 1e3:.3f} ms)")
    run.headline("float64 against float32, median time a call: " + ", ".join(costs))


if __name__ == "__main__":
    main()
