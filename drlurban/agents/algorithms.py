"""The agents by name, and their settings: `ALGOS[name]` is the agent class, and
`make_config(name, overrides)` its config dataclass (the paper's defaults, updated by a dict
of overrides as `--set KEY=VALUE` and config.json give them)."""

from __future__ import annotations

import dataclasses

from drlurban.agents.ddpg import DDPG
from drlurban.agents.ddqn import DDQN
from drlurban.agents.sac import SAC
from drlurban.agents.td3 import TD3

ALGOS: dict[str, type] = {"ddqn": DDQN, "td3": TD3, "sac": SAC, "ddpg": DDPG}


def make_config(algo: str, overrides=None):
    """The agent's config dataclass: defaults, a config instance, or a dict of overrides."""
    Config = ALGOS[algo].Config
    if isinstance(overrides, Config):
        return overrides
    cfg = Config()
    if overrides:
        fields = {f.name: f for f in dataclasses.fields(Config)}
        unknown = set(overrides) - set(fields)
        if unknown:
            raise ValueError(f"unknown {algo} config fields: {sorted(unknown)}")
        values = {k: _like(getattr(cfg, k), v) for k, v in overrides.items()}
        cfg = dataclasses.replace(cfg, **values)
    return cfg


def _like(default, value):
    """`value` in the type of the field's default: JSON lists back to tuples, a command-line
    2019 to "2019" for a string field, 1 to 1.0 for a float one."""
    if isinstance(value, list):
        return tuple(value)
    if isinstance(default, str) and not isinstance(value, str):
        return str(value)
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value
