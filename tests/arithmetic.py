"""Whether this CPU rounds float32 sums as the CPU that made the shipped results.

Bit-for-bit repetition holds on one kind of CPU only (scripts/agent_update_trace.py): on
another, the last bits of the encoder's and the networks' sums differ, and a drive grows
them. The reference trace (tests/data/agent_update_trace.json) was recorded on the CPU kind
that made the shipped results; this CPU rounds as that one where it repeats the trace of
the agents whose arithmetic the shipped agents use (DDQN's dense nets, SAC 2018's policy
and critics), and numpy's AVX-512 loops compute the simulation as they did there."""

from __future__ import annotations

import importlib.util
import warnings
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def trace_script():
    """scripts/agent_update_trace.py as a module."""
    spec = importlib.util.spec_from_file_location("agent_update_trace", ROOT / "scripts" / "agent_update_trace.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def same_trace(now: dict, recorded: dict) -> bool:
    """The same actions, logged losses and final weights; the record may log more losses
    than the agent now does (SAC once padded its log with zeros)."""
    return (now["actions"] == recorded["actions"] and set(now["losses"]) <= set(recorded["losses"])
            and all(values == recorded["losses"][loss] for loss, values in now["losses"].items())
            and now["nets"] == recorded["nets"])


@cache
def rounds_as_the_shipped_runs() -> bool:
    """True where this CPU repeats the reference trace of DDQN and SAC 2018 bit for bit and
    numpy computes the simulation as where the shipped runs were made: with its AVX-512
    loops, which `import drlurban` before numpy now switches off (drlurban.sim.numpy_loops)."""
    from drlurban.sim.numpy_loops import avx512_loops_active

    if not avx512_loops_active():
        return False
    script = trace_script()
    reference, _ = script.recorded_traces()
    return all(same_trace(script.trace(name, reference[name]["updates"]), reference[name]) for name in ("ddqn", "sac2018"))


def warn_other_cpu(what: str) -> None:
    """A warning that `what` was checked on this CPU only, not against the shipped record."""
    warnings.warn(f"{trace_script().cpu_description()} rounds float32 sums, or numpy here computes the simulation, "
                  f"otherwise than where the shipped results were made: {what} checked for repetition on this CPU, not against the published episodes")
