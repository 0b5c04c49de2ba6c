"""Command line: `python -m drlurban COMMAND ...` (see `python -m drlurban --help`).

A user error (a bad flag or setting, a missing or existing file) prints one line,
`drlurban: error: <message>`, and exits with status 2; `--debug` (before the command) prints
the traceback above it. Any other exception is a bug and ends with its traceback.
"""

from __future__ import annotations

import argparse
import sys
import traceback

#: What a command raises for bad input (SystemExit with a message, too).
USER_ERRORS = (ValueError, FileExistsError, FileNotFoundError, argparse.ArgumentTypeError)


class UsageError(SystemExit):
    """Exit status 2 for a user error; its str() is the message (printed on one line)."""

    def __init__(self, message: str):
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


def refuse(message: str, debug: bool = False) -> UsageError:
    """Prints the error line (after the traceback with `debug`) and returns the exit to raise."""
    if debug:
        traceback.print_exc()
    print(f"drlurban: error: {message}", file=sys.stderr)
    return UsageError(message)


class Parser(argparse.ArgumentParser):
    """argparse, with a bad flag reported as one line (`drlurban: error: argument --steps: ...`)."""

    def error(self, message: str):
        raise refuse(f"{message} (see {self.prog} --help)")


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m drlurban", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="print the traceback of an error, not only its message")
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
    try:
        outcome = args.func(args)
    except USER_ERRORS as error:
        raise refuse(str(error), args.debug) from error
    except SystemExit as error:
        if isinstance(error, UsageError) or error.code is None or isinstance(error.code, int):
            raise  # an exit status of its own (an interrupted sweep: 128 + the signal)
        raise refuse(str(error.code), args.debug) from error
    return outcome if type(outcome) is int else 0  # some commands return their results


if __name__ == "__main__":
    sys.exit(main())
