"""Progress of a running simulation, for whoever wants to show it (a progress bar).

The closed loops call the active hook's ``start(duration)`` once and ``update(t)`` with the
simulated time as they go; nothing is called when no hook is set (the default), and the
compiled loop never reports (its hot loop stays free of Python calls). A command line sets a
hook around :func:`adaptarm.simulate` with :func:`reporting`.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Protocol


class ProgressHook(Protocol):
    """What a loop reports to: the horizon once, then the simulated time as it advances."""

    def start(self, duration: float) -> None:
        """A run of ``duration`` seconds (simulated) begins."""

    def update(self, t: float) -> None:
        """The run has reached simulated time ``t`` (calls may repeat or go back a little)."""


_HOOK: contextvars.ContextVar[ProgressHook | None] = contextvars.ContextVar(
    "adaptarm_progress", default=None
)


@contextlib.contextmanager
def reporting(hook: ProgressHook | None):
    """Make ``hook`` receive the progress of every simulation run inside the ``with`` block."""
    token = _HOOK.set(hook)
    try:
        yield hook
    finally:
        _HOOK.reset(token)


def current() -> ProgressHook | None:
    """The active hook (None when nobody listens)."""
    return _HOOK.get()


def tracking(rhs, hook: ProgressHook):
    """``rhs(t, y)`` that also tells ``hook`` the time it is evaluated at."""
    update = hook.update

    def rhs_tracked(t, y):
        update(t)
        return rhs(t, y)

    return rhs_tracked


__all__ = ["reporting", "current", "tracking", "ProgressHook"]
