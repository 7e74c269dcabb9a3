"""Sphinx directives that put the generated references into the pages.

``.. adaptarm-scenario-keys::`` inserts the scenario key reference (:mod:`scenario_keys`),
``.. adaptarm-cli::`` the command-line reference (:mod:`cli_reference`). Both are generated at
build time from the code, so they cannot drift from it. A scenario key without a unit entry
(:mod:`scenario_units`), or an entry for a key the schema no longer accepts, is a warning,
which the documented build (``-W``) turns into an error.
"""

from __future__ import annotations

import os
import re
import sys

from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from docutils import nodes
from sphinx.util import logging
from sphinx.util.nodes import nested_parse_with_titles

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cli_reference  # noqa: E402
import scenario_keys  # noqa: E402

logger = logging.getLogger(__name__)


class _Generated(Directive):
    has_content = False

    def text(self) -> str:  # pragma: no cover - overridden
        raise NotImplementedError

    def run(self):
        env = self.state.document.settings.env
        node = nodes.section()
        node.document = self.state.document
        lines = StringList(self.text().splitlines(), source=env.docname)
        nested_parse_with_titles(self.state, lines, node)
        return node.children


class ScenarioKeys(_Generated):
    def text(self) -> str:
        keys = scenario_keys.collect()
        for path in scenario_keys.missing_units(keys):
            logger.warning("scenario key %s has no entry in docs/_ext/scenario_units.py", path,
                           location=self.state.document.settings.env.docname)
        for path in scenario_keys.stale_units(keys):
            logger.warning("docs/_ext/scenario_units.py describes %s, which the schema does "
                           "not accept", path, location=self.state.document.settings.env.docname)
        return scenario_keys.reference_rst(keys)


class CommandLine(_Generated):
    def text(self) -> str:
        return cli_reference.reference_rst()


_LITERAL = re.compile(r"(``.+?``|:math:`[^`]*`|`[^`]*`)")


def _escape_bars(line: str) -> str:
    """``|x|`` written as plain text (an absolute value, a norm) escaped, so that
    reStructuredText does not read it as a substitution; literals and inline maths kept."""
    parts = _LITERAL.split(line)
    return "".join(p if i % 2 else p.replace("\\|", "\0").replace("|", "\\|").replace("\0", "\\|")
                   for i, p in enumerate(parts))


def escape_absolute_values(app, what, name, obj, options, lines):
    """Docstrings write |q'| and |W_i|^2 in plain text: escape their bars outside maths
    directives, literal blocks and tables."""
    block_indent = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if block_indent is not None:
            if stripped and indent <= block_indent:
                block_indent = None
            else:
                continue
        if stripped.startswith(".. math::") or stripped.endswith("::"):
            block_indent = indent
            if stripped.startswith(".. math::"):
                continue
        if stripped.startswith(("+", "|")) or "|" not in line:
            continue
        lines[i] = _escape_bars(line)


def setup(app):
    app.connect("autodoc-process-docstring", escape_absolute_values)
    app.add_directive("adaptarm-scenario-keys", ScenarioKeys)
    app.add_directive("adaptarm-cli", CommandLine)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
