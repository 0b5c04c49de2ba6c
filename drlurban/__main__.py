"""Command line: `python -m drlurban COMMAND ...` (see `python -m drlurban --help`)."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drlurban", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from drlurban.experiments import ablations, demo, reproduce
    from drlurban.vae import cli as vae_cli
    from drlurban.agents import cli as agents_cli

    demo.add_parser(commands)
    agents_cli.add_train_parser(commands)
    agents_cli.add_evaluate_parser(commands)
    vae_cli.add_parsers(commands)
    reproduce.add_parsers(commands)
    ablations.add_parsers(commands)
    args = parser.parse_args(argv)
    outcome = args.func(args)
    return outcome if type(outcome) is int else 0  # some commands return their results


if __name__ == "__main__":
    sys.exit(main())
