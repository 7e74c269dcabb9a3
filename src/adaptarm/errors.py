"""Exceptions raised by adaptarm.

Every error that bad input can cause is an :class:`AdaptarmError` whose message is one line that
names what is wrong; the command line prints it and exits with status 2.
"""

from __future__ import annotations


class AdaptarmError(Exception):
    """Base class of adaptarm's own errors (one-line, user-facing messages)."""


class ScenarioError(AdaptarmError, ValueError):
    """A scenario (TOML file or dict) is malformed: unknown key, wrong type, bad value."""


class ModelError(AdaptarmError, ValueError):
    """A robot model cannot be built (bad parameters, bad URDF, unknown robot)."""


class SimulationError(AdaptarmError, RuntimeError):
    """A closed-loop integration failed; the message says why."""


class DefaultWarning(UserWarning):
    """A scenario left out a key whose default changes what the law does (``Ki`` off, Gamma =
    I, P_hat(0) = 0): said once, in one line, so that a default is never a surprise."""
