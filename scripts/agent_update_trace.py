"""A fingerprint of each agent's learning: what its `explore` and `update` return over a fixed
sequence of random mini-batches, and the weights it ends with.

    python scripts/agent_update_trace.py            # writes tests/data/agent_update_trace.json

Every agent (SAC 2018, SAC 2019, TD3, DDQN, DDPG) is built through `ALGOS` with seed 0 after
`torch.manual_seed(0)`, on one torch thread, and then alternates one exploring action and one
update on a mini-batch drawn from its own seeded generator, for `UPDATES` updates. The trace
keeps, per logged loss and for the actions, the SHA-256 of the float32 values of all steps
(and the first and last values, to read), and the SHA-256 of every tensor of the agent's
`nets` at the end. Two versions of the code give the same trace only if they draw the same
random numbers in the same order and do the same floating-point arithmetic: a rewrite of an
agent that claims to change no behaviour is checked against the trace of the code before it
(`tests/test_agents_units.py::test_updates_repeat_the_recorded_trace`).

The same code gives the same trace on one kind of CPU only: float32 sums are rounded in an
order that depends on the CPU (its vector width, its BLAS kernels), so the last bits of a
loss differ between, say, the CPU that made `OUT` and the shipped results and an AMD EPYC,
and 300 updates later the weights do too. `--add-cpu` records this CPU's trace beside
the reference, under its description (`cpu_description`), in `OTHER_CPUS`; run it with the
code before a change, so that the change can be checked bit for bit on this CPU too.

    python scripts/agent_update_trace.py --add-cpu  # this CPU's trace, into OTHER_CPUS
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from drlurban.agents.algorithms import ALGOS, make_config

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "agent_update_trace.json"
OTHER_CPUS = OUT.with_name("agent_update_trace_other_cpus.json")  # description -> the traces on such a CPU
UPDATES = 300
LATENT = gym.spaces.Box(-np.inf, np.inf, (16,), np.float32)
IMAGE = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
BOX = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

#: name -> (algo, config overrides, observation space, action space, batch size)
AGENTS = {
    "sac2018": ("sac", {"variant": "2018", "hidden_sizes": (64, 32)}, LATENT, BOX, 32),
    "sac2019": ("sac", {"variant": "2019", "hidden_sizes": (64, 32)}, LATENT, BOX, 32),
    "td3": ("td3", {}, LATENT, BOX, 32),
    "ddqn": ("ddqn", {"hidden_sizes": (64, 32)}, LATENT, gym.spaces.Discrete(5), 32),
    "ddpg": ("ddpg", {}, IMAGE, BOX, 8),
}


def random_batch(g: torch.Generator, n: int, observation_space, action_space) -> dict[str, torch.Tensor]:
    """A mini-batch as `ReplayBuffer.sample` gives it, drawn from `g`."""
    shape = (n, *observation_space.shape)
    if observation_space.dtype == np.uint8:
        obs, next_obs = (torch.randint(0, 256, shape, generator=g, dtype=torch.uint8) for _ in range(2))
    else:
        obs, next_obs = (torch.randn(shape, generator=g) for _ in range(2))
    if isinstance(action_space, gym.spaces.Discrete):
        action = torch.randint(0, int(action_space.n), (n,), generator=g)
    else:
        action = torch.rand(n, *action_space.shape, generator=g) * 2 - 1
    return {"obs": obs, "action": action, "reward": torch.randn(n, generator=g), "next_obs": next_obs,
            "terminated": (torch.rand(n, generator=g) < 0.2).float()}


def _digest(values) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype=np.float32).tobytes()).hexdigest()


def trace(name: str, updates: int = UPDATES) -> dict:
    """The fingerprint of agent `name` (a key of `AGENTS`) over `updates` updates."""
    algo, overrides, observation_space, action_space, batch_size = AGENTS[name]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        agent = ALGOS[algo](observation_space, action_space, make_config(algo, overrides), seed=0)
        g = torch.Generator().manual_seed(1)
        actions, losses = [], {}
        for step in range(updates):
            batch = random_batch(g, batch_size, observation_space, action_space)
            actions.append(np.asarray(agent.explore(batch["obs"][0].numpy(), step, step % 8), dtype=np.float32).ravel())
            for key, value in agent.update(batch).items():
                losses.setdefault(key, []).append(float(value))
    finally:
        torch.set_num_threads(threads)
    return {
        "updates": updates,
        "actions": _digest(np.concatenate(actions)),
        "losses": {k: {"sha256": _digest(v), "first": v[0], "last": v[-1], "count": len(v)} for k, v in sorted(losses.items())},
        "nets": {k: hashlib.sha256(t.detach().contiguous().cpu().numpy().tobytes()).hexdigest()
                 for k, t in agent.nets.state_dict().items()},
    }


def cpu_description() -> str:
    """What decides the rounding of this CPU's float32 sums, as a key of OTHER_CPUS: its
    vendor and model name (from /proc/cpuinfo, where there is one) and the widest vector
    instructions torch uses on it ("AMD EPYC, GenuineIntel ..., torch AVX512")."""
    import platform

    fields = {}
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    name = ", ".join(v for v in (fields.get("vendor_id"), fields.get("model name")) if v) or platform.processor() or "unknown CPU"
    return f"{name}, torch {torch.backends.cpu.get_cpu_capability()}"


def recorded_traces() -> tuple[dict, dict | None]:
    """The reference traces (`OUT`) and this CPU's own (from OTHER_CPUS; None if none)."""
    others = json.loads(OTHER_CPUS.read_text()) if OTHER_CPUS.is_file() else {}
    return json.loads(OUT.read_text()), others.get(cpu_description())


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=None, help=f"the JSON file to write (default {OUT})")
    p.add_argument("--add-cpu", action="store_true",
                   help=f"record this CPU's traces under its description in {OTHER_CPUS.name}, beside the reference")
    args = p.parse_args(argv)
    traces = {name: trace(name) for name in AGENTS}
    if args.add_cpu:
        reference = json.loads(OUT.read_text())
        if all(traces[name] == reference.get(name) for name in AGENTS):
            print(f"this CPU ({cpu_description()}) gives the reference traces of {OUT.name}: nothing to add")
            return
        out = args.out or OTHER_CPUS
        others = json.loads(out.read_text()) if out.is_file() else {}
        others[cpu_description()] = traces
        out.write_text(json.dumps(others, indent=1, sort_keys=True) + "\n")
        print(f"wrote {out}: {cpu_description()}: {', '.join(traces)}")
        return
    out = args.out or OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(traces, indent=1) + "\n")
    print(f"wrote {out}: {', '.join(traces)}")


if __name__ == "__main__":
    main()
