"""Gradient updates per second of our SAC, TD3 and DDQN against Stable-Baselines3's SAC, TD3
and DQN, same layer sizes, batch 256, 64-d observations (the latent state) and 2-d actions
(9 discrete ones for DDQN), in one process.

    python benchmarks/agent_speed.py [--updates 100] [--repeats 10] [--threads 1]

(from the repository root, with drlurban installed or PYTHONPATH=.)

Both sides include drawing the mini-batch from their replay buffer. SB3's SAC is the 2019
algorithm (twin target Q, learned temperature): compare it with our `SAC2019`; the
paper's 2018 version (with a value network) is timed too. SB3's TD3 policy has no batch
norm; ours has the paper's. SB3's DQN regresses with the Huber loss and clips the gradient
norm to 10, as our DDQN by default; our DDQN with the plain squared error and no clip is
timed too (`ddqn_mse`: what the clip costs). The functions are timed in alternation, `--repeats` rounds, and the best
rate of each is reported (other processes may share the machine).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import record
from drlurban.agents import DDQN, SAC, SAC2019, TD3, DDQNConfig, ReplayBuffer, SACConfig, TD3Config

OBS, ACT, BATCH = 64, 2, 256


class LatentEnv(gym.Env):
    observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (ACT,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(OBS, np.float32), {}

    def step(self, action):
        return np.zeros(OBS, np.float32), 0.0, False, False, {}


class DiscreteLatentEnv(LatentEnv):
    action_space = gym.spaces.Discrete(9)


def transitions(n: int, seed: int = 0, discrete: bool = False):
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 9, n) if discrete else rng.uniform(-1, 1, (n, ACT)).astype(np.float32)
    return (rng.standard_normal((n, OBS)).astype(np.float32), actions,
            rng.standard_normal(n).astype(np.float32), rng.standard_normal((n, OBS)).astype(np.float32))


def rates(fns: dict, updates: int, repeats: int) -> tuple[dict, dict]:
    """Best updates per second of each function, by CPU time of this process and by wall
    time. The functions are timed in alternation, `repeats` rounds, so that load from other
    processes hits all of them alike; with one torch thread the CPU-time rate hardly depends
    on that load."""
    for fn in fns.values():
        fn(max(10, updates // 5))  # warm-up
    cpu, wall = dict.fromkeys(fns, 0.0), dict.fromkeys(fns, 0.0)
    for _ in range(repeats):
        for name, fn in fns.items():
            c0, w0 = time.process_time(), time.perf_counter()
            fn(updates)
            cpu[name] = max(cpu[name], updates / (time.process_time() - c0))
            wall[name] = max(wall[name], updates / (time.perf_counter() - w0))
    return cpu, wall


def ours(agent_cls, config, n_fill: int):
    env = DiscreteLatentEnv if agent_cls is DDQN else LatentEnv
    agent = agent_cls(env.observation_space, env.action_space, config, seed=0)
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, 100_000, seed=0)
    for o, a, r, o2 in zip(*transitions(n_fill, discrete=agent_cls is DDQN)):
        buf.add(o, a, r, o2, False)

    def run(n):
        for _ in range(n):
            agent.update(buf.sample(BATCH))
    return run


def sb3(algo: str, net_arch, n_fill: int):
    from stable_baselines3 import DQN as SB3DQN, SAC as SB3SAC, TD3 as SB3TD3
    from stable_baselines3.common.logger import configure

    env = DiscreteLatentEnv() if algo == "dqn" else LatentEnv()
    if algo == "dqn":  # Huber loss, gradient norm clipped to 10 (SB3's defaults)
        model = SB3DQN("MlpPolicy", env, learning_rate=1e-3, batch_size=BATCH, buffer_size=100_000,
                       learning_starts=0, policy_kwargs=dict(net_arch=list(net_arch)), device="cpu", seed=0)
    elif algo == "sac":
        model = SB3SAC("MlpPolicy", env, learning_rate=3e-4, batch_size=BATCH, buffer_size=100_000,
                       learning_starts=0, policy_kwargs=dict(net_arch=list(net_arch)), device="cpu", seed=0)
    else:
        model = SB3TD3("MlpPolicy", env, learning_rate=1e-3, batch_size=BATCH, buffer_size=100_000,
                       learning_starts=0, policy_delay=2, policy_kwargs=dict(net_arch=list(net_arch)), device="cpu", seed=0)
    model.set_logger(configure(None, []))
    obs, act, rew, obs2 = transitions(n_fill, discrete=algo == "dqn")
    for o, a, r, o2 in zip(obs, act, rew, obs2):
        model.replay_buffer.add(o[None], o2[None], a[None], np.array([r]), np.array([False]), [{}])

    def run(n):
        model.train(gradient_steps=n, batch_size=BATCH)
    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--fill", type=int, default=10_000, help="transitions in the buffers")
    record.add_argument(p)
    args = p.parse_args()
    with record.recording(args, "agent_speed") as run:
        measure(args, run)


def measure(args: argparse.Namespace, run: record.Run) -> None:
    torch.set_num_threads(args.threads)
    sac_arch, td3_arch = (256, 128, 64, 32), (64, 200, 20)
    fns = {
        "sac2019": ours(SAC2019, SACConfig(variant="2019"), args.fill),
        "sac2018": ours(SAC, SACConfig(variant="2018"), args.fill),
        "sb3_sac": sb3("sac", sac_arch, args.fill),
        "td3": ours(TD3, TD3Config(), args.fill),
        "sb3_td3": sb3("td3", td3_arch, args.fill),
        "ddqn": ours(DDQN, DDQNConfig(), args.fill),
        "ddqn_mse": ours(DDQN, DDQNConfig(loss="mse", max_grad_norm=None), args.fill),
        "sb3_dqn": sb3("dqn", sac_arch, args.fill),
    }
    cpu, wall = rates(fns, args.updates, args.repeats)
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch {BATCH}, best of {args.repeats} x {args.updates} updates")
    pairs = [("SAC 2019 vs SB3 SAC", "sac2019", "sb3_sac"),
             ("SAC 2018 (paper) vs SB3 SAC", "sac2018", "sb3_sac"),
             ("TD3 vs SB3 TD3", "td3", "sb3_td3"),
             ("DDQN vs SB3 DQN", "ddqn", "sb3_dqn"),
             ("DDQN, Huber+clip vs square", "ddqn", "ddqn_mse")]
    for name, mine, theirs in pairs:
        print(f"{name:28s} CPU time: {mine} {cpu[mine]:7.1f} upd/s  {theirs} {cpu[theirs]:7.1f} upd/s  ratio {cpu[mine] / cpu[theirs]:5.2f}x"
              f"   | wall: ratio {wall[mine] / wall[theirs]:5.2f}x")
    run.headline(f"gradient updates per CPU second, ours against Stable-Baselines3's at the same sizes, {args.threads} "
                 "thread(s): " + ", ".join(f"{name} {cpu[mine] / cpu[theirs]:.2f}x" for name, mine, theirs in pairs))


if __name__ == "__main__":
    main()
