"""Whether this CPU rounds float32 sums as the CPU that made the shipped results.

Bit-for-bit repetition holds on one kind of CPU only (scripts/agent_update_trace.py): on
another, the last bits of the encoder's and the networks' sums differ, and a drive grows
them. The reference trace (tests/data/agent_update_trace.json) was recorded on the CPU kind
that made the shipped results; this CPU rounds as that one where it repeats the trace of
the agents whose arithmetic the shipped agents use (DDQN's dense nets, SAC 2018's policy
and critics)."""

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
    """True where this CPU repeats the reference trace of DDQN and SAC 2018 bit for bit."""
    script = trace_script()
    reference, _ = script.recorded_traces()
    return all(same_trace(script.trace(name, reference[name]["updates"]), reference[name]) for name in ("ddqn", "sac2018"))


def warn_other_cpu(what: str) -> None:
    """A warning that `what` was checked on this CPU only, not against the shipped record."""
    warnings.warn(f"{trace_script().cpu_description()} rounds float32 sums otherwise than the CPU that made the "
                  f"shipped results: {what} checked for repetition on this CPU, not against the published episodes")
