"""The command-line reference, generated from adaptarm's argument parser
(:func:`adaptarm.cli.build_parser`): every command, its usage and every option with its
default and help. Plain Python (no Sphinx), like :mod:`scenario_keys`.
"""

from __future__ import annotations

import argparse


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _help(action: argparse.Action) -> str:
    text = action.help or ""
    if "%(" in text:
        text = text % {**vars(action), "prog": ""}
    return " ".join(text.split())


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar or action.dest.upper()
    meta = ""
    if action.nargs != 0:
        meta = action.metavar or (action.dest.upper() if not action.choices else
                                  "{" + ",".join(map(str, action.choices)) + "}")
        meta = " " + (" ".join(meta) if isinstance(meta, tuple) else meta)
    return ", ".join(f"{o}{meta}" for o in action.option_strings)


def options(parser: argparse.ArgumentParser) -> list[dict[str, str]]:
    """The arguments of one parser: flags, default and help each (``--help`` left out)."""
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        default = action.default
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            shown = ""
        elif default is None or default is argparse.SUPPRESS or not action.option_strings:
            shown = "required" if action.required or not action.option_strings else ""
        else:
            shown = repr(default) if isinstance(default, str) else str(default)
        rows.append({"flags": _flags(action), "default": shown, "help": _help(action)})
    return rows


def commands() -> dict[str, argparse.ArgumentParser]:
    """Every subcommand's parser, in help order."""
    from adaptarm.cli import build_parser

    return _subparsers(build_parser())


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|") or "—"


def reference_rst() -> str:
    """The reference as reStructuredText: a section per command."""
    from adaptarm.cli import build_parser

    top = build_parser()
    out: list[str] = []
    out += ["``adaptarm``", "-" * 12, "", " ".join((top.description or "").split()), "",
            ".. code-block:: text", "", "   " + top.format_usage().strip(), ""]
    for name, parser in _subparsers(top).items():
        title = f"``adaptarm {name}``"
        desc = " ".join((parser.description or "").split())
        out += [title, "-" * len(title), "", desc, "", ".. code-block:: text", ""]
        out += ["   " + line for line in parser.format_usage().strip().splitlines()]
        out += ["", ".. list-table::", "   :header-rows: 1", "   :widths: 30 15 55", "",
                "   * - argument", "     - default", "     - what it does"]
        for row in options(parser):
            out += [f"   * - ``{row['flags']}``", f"     - {_cell(row['default'])}",
                    f"     - {_cell(row['help'])}"]
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    print(reference_rst())
