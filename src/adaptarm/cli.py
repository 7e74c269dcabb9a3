"""The ``adaptarm`` command line: a thin layer over :func:`adaptarm.load_scenario` and
:func:`adaptarm.simulate`.

Each subcommand lives in ``adaptarm.commands.<name>`` and provides ``add_parser(subparsers)``
(which sets ``func``) ; bad input is reported as one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
import warnings

from .errors import AdaptarmError

#: subcommand modules under adaptarm.commands, in help order
COMMANDS = ["paper", "run", "robots", "sweep", "compare", "animate"]

#: the subcommands that write figures, and the formats they write (adaptarm.style.FORMATS)
FIGURE_COMMANDS = ("paper", "run", "sweep", "compare")
FIGURE_FORMATS = ("png", "svg", "pdf")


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
    for name in (n for n in FIGURE_COMMANDS if n in sub.choices):
        sub.choices[name].add_argument(
            "--format",
            choices=FIGURE_FORMATS,
            default="png",
            dest="figure_format",
            help="file format of the figures (default png; with pdf a PNG beside each figure "
            "for report.html)",
        )
    return parser


_PACKAGE = os.path.dirname(os.path.abspath(__file__))
_default_showwarning = warnings.showwarning


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning adaptarm gives (an inertia balanced, workers capped, ...) as one line
    ``adaptarm: warning: ...``; other libraries' warnings in Python's own form."""
    if not os.path.abspath(filename).startswith(_PACKAGE + os.sep):
        _default_showwarning(message, category, filename, lineno, file, line)
        return
    text = " ".join(str(message).split()) or category.__name__
    print(f"adaptarm: warning: {text}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input)."""
    from .figure_pool import mark

    mark()  # the window over which a command's figure workers judge the machine starts here
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["adaptarm", *argv])  # recorded in report.html
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except AdaptarmError as exc:
        print(f"adaptarm: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("adaptarm: interrupted", file=sys.stderr)
        return 130


def console(argv: list[str] | None = None) -> int:
    """The ``adaptarm`` command's entry point (and ``python -m adaptarm``'s): :func:`main`,
    then the process's objects are frozen out of the garbage collector (:func:`gc.freeze`)
    before it exits.

    The interpreter's last collection at exit would scan every object the command loaded
    (Numba's compiled functions and their types, SciPy, Matplotlib): 0.4-0.5 s of a 3 s
    ``adaptarm paper``. What the exit does for a user is still done: the exit handlers run,
    standard output and error are flushed, and each output file was already written and
    closed (atomically) by the command. Code that calls :func:`main` itself keeps its
    collector as it was."""
    import gc

    try:
        return main(argv)
    finally:
        gc.freeze()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
