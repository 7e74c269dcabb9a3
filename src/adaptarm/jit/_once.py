"""Putting a change to Numba's compiler in place once per process, behind a switch."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


def installer(switch: str, install: Callable[[], bool]) -> Callable[[], bool]:
    """A function that runs ``install`` (which puts a change in place and says whether it
    did) at its first call in the process, unless the environment variable ``switch`` is
    ``0``, and gives that answer at every call; its ``ran()`` says whether it has been
    called in this process."""
    done: list[bool] = []
    lock = threading.Lock()

    def run() -> bool:
        if not done:
            with lock:
                if not done:
                    done.append(os.environ.get(switch, "1") != "0" and install())
        return done[0]

    run.ran = lambda: bool(done)  # type: ignore[attr-defined]  # (whether it has been called)
    return run
