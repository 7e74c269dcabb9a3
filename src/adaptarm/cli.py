"""The ``adaptarm`` command line: a thin layer over :func:`adaptarm.load_scenario` and
:func:`adaptarm.simulate`.

Each subcommand lives in ``adaptarm.commands.<name>`` and provides ``add_parser(subparsers)``
(which sets ``func``) ; bad input is reported as one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys

from .errors import AdaptarmError

#: subcommand modules under adaptarm.commands, in help order
COMMANDS = ["paper", "run", "robots", "sweep", "compare", "animate"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand of ``COMMANDS``."""
    from . import __version__

    parser = _Parser(
        prog="adaptarm",
        description="Adaptive control of robot manipulators with unknown actuator gains.",
    )
    parser.add_argument("--version", action="version", version=f"adaptarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input)."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["adaptarm", *argv])  # recorded in report.html
    try:
        return int(args.func(args) or 0)
    except AdaptarmError as exc:
        print(f"adaptarm: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("adaptarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
