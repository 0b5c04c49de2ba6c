"""DDPG updates per second on a critic holding subnormal weights: our update (subnormals
flushed to zero) against the same update with subnormals kept (torch's default), in one
process.

    python benchmarks/ddpg_subnormals.py [--updates 20] [--repeats 5] [--share 0.2]

(from the repository root, with drlurban installed or PYTHONPATH=.)

The critic's L2 weight decay shrinks the weights that get no gradient towards zero until they
are subnormal (`drlurban/agents/ddpg.py`). Here a
share `--share` of each of the critic's weight tensors, picked at random, is set to 1e-39, in
both agents alike; 64x64x3 images, batch 16, one torch thread. The learning rates are set to 0 in
the optimizers (the config accepts none), so
that the timed updates do all their work but leave the weights as set (in training, the
decayed weights get no gradient and stay subnormal). The two are timed in alternation,
`--repeats` rounds, and the best CPU-time rate of each is reported, so that load from other
processes hits both alike.
"""

from __future__ import annotations

import argparse
import copy
import time

import gymnasium as gym
import numpy as np
import torch

import record
from drlurban.agents import DDPG, make_config

IMAGE = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
ACTION = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def agent_with_subnormal_critic(share: float, seed: int = 0) -> DDPG:
    agent = DDPG(IMAGE, ACTION, make_config("ddpg"), seed=seed)
    for optimizer in agent.optimizers.values():  # lr 0 (the config refuses it): the weights stay as set
        for group in optimizer.param_groups:
            group["lr"] = 0.0
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in agent.critic.named_parameters():
            if name.endswith("weight"):
                p[torch.rand(p.shape, generator=g) < share] = 1e-39
    return agent


def batch(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randint(0, 256, (16, 64, 64, 3), dtype=torch.uint8, generator=g),
        "next_obs": torch.randint(0, 256, (16, 64, 64, 3), dtype=torch.uint8, generator=g),
        "action": torch.rand(16, 2, generator=g) * 2 - 1,
        "reward": torch.randn(16, generator=g),
        "terminated": torch.zeros(16),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=20, help="updates a round (default 20)")
    p.add_argument("--repeats", type=int, default=5, help="rounds (default 5)")
    p.add_argument("--share", type=float, default=0.2, help="share of the critic's weights made subnormal (default 0.2)")
    record.add_argument(p)
    args = p.parse_args(argv)
    if not 0.0 <= args.share <= 1.0:
        p.error(f"--share must lie in [0, 1], got {args.share}")
    with record.recording(args, "ddpg_subnormals", argv=argv) as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    torch.set_num_threads(1)

    flushed = agent_with_subnormal_critic(args.share)
    kept = copy.deepcopy(flushed)
    b = batch()
    updates = {"flushed (ours)": flushed.update, "kept (reference)": kept._update}
    best = {name: 0.0 for name in updates}
    for _ in range(args.repeats):
        for name, update in updates.items():
            start = time.process_time()
            for _ in range(args.updates):
                update(b)
            best[name] = max(best[name], args.updates / (time.process_time() - start))
    print(f"DDPG update, 64x64x3 images, batch 16, {args.share:.0%} of the critic's weights subnormal, 1 thread")
    for name, rate in best.items():
        print(f"  {name:18s} {rate:7.1f} updates/s")
    print(f"  ratio ours / reference: {best['flushed (ours)'] / best['kept (reference)']:.1f}")
    run.headline(f"DDPG's update with subnormals flushed against kept, {args.share:.0%} of the critic's weights "
                 f"subnormal: {best['flushed (ours)'] / best['kept (reference)']:.1f}x the updates per CPU second")


if __name__ == "__main__":
    main()
