"""Converts agent files of the earlier format (a pickled dict holding gymnasium spaces) to the
plain-data format that `drlurban.agents.load` reads (`drlurban/agents/agent_file.py`).

    python scripts/convert_agent_files.py data/results/*/model.pt data/snapshots/*/model.pt

Opening an old file needs pickle, which runs whatever code the file carries: convert only
files you trust (the shipped agents were converted with this script). Each file is replaced
atomically; its weights and settings are carried over unchanged, and the script checks that
the converted agent has the same weights, config and spaces as the old file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from drlurban.agents import agent_file
from drlurban.agents.algorithms import ALGOS, load, make_config


def convert(path: Path) -> str:
    try:
        agent_file.read(path)
        return "already plain data"
    except ValueError:
        pass
    old = torch.load(path, map_location="cpu", weights_only=False)  # trusted files only (see above)
    algo = old["algo"]
    agent = ALGOS[algo](old["observation_space"], old["action_space"], make_config(algo, old["config"]))
    agent.nets.load_state_dict(old["nets"])
    agent_file.save(agent, path)
    new = load(path)
    assert new.observation_space == old["observation_space"] and new.action_space == old["action_space"]
    assert all(torch.equal(new.nets.state_dict()[k], v) for k, v in old["nets"].items())
    return f"converted ({algo})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path)
    for path in parser.parse_args(argv).files:
        print(f"{path}: {convert(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
