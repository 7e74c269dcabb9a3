"""What a first compiled run compiles besides its loop, compiled in a second process meanwhile.

A compiled loop's first compile on a machine takes seconds, in one process, and the machine's
other cores are idle meanwhile. Some of what the run compiles is compiled functions of their
own, each compiled when first reached: on an analytic robot the controller step (of the
paper's law and its comparisons) and the plant's RK4 steps (of a built-in law's loop; the
loop's compile waits for each, :func:`adaptarm.jit.binding.compile_shared`), a URDF robot's
recursions (``mass_and_bias``, ``mass_matrix``, the regressor: some 11 s of a first Panda
run, when the loop's type inference reaches their calls), the trajectory kernels the loop
calls, and after the loop the drift monitor's regressor over the run and the Result's metric
row. :func:`start` runs an entry that compiles them
(``adaptarm.simulation.compiled.engine.warm_first_run``: each with the argument types the run
gives it) in a new Python process, which writes them to Numba's disk cache. When
the run reaches one, Numba looks in that cache first and loads what the second process has
finished, or compiles it itself as before: the compiled code is the same either way (Numba
links a cached function's code into the loop as it links one it has just compiled).

The engine starts it only for a loop that compiles for the first time (no cache of it yet),
where the machine has a core free beside the run (not where other work, a parallel test run
or a sweep's workers, keeps it busy); it runs at a lower priority (``nice`` 10) and is stopped
when the process that started it exits. ``ADAPTARM_PREWARM=0`` turns it off, ``=1`` starts it
wherever the machine has more than one core.
"""

from __future__ import annotations

import atexit
import importlib
import os
import pickle
import subprocess
import sys
import threading
from typing import Any

from .._machine import others_busy, usable_cores

_LOCK = threading.Lock()
_RUNNING: list[subprocess.Popen] = []
#: the entries handed to a second process in this process (once each)
_STARTED: set[str] = set()


def _flags(geom: Any) -> Any:
    """Which arrays of ``geom`` (an array, or a tuple of them) are writable: a pickled array
    comes back writable, and Numba types a read-only array differently."""
    if isinstance(geom, tuple):
        return tuple(_flags(g) for g in geom)
    return bool(getattr(getattr(geom, "flags", None), "writeable", True))


def _restore(geom: Any, flags: Any) -> Any:
    if isinstance(geom, tuple):
        items = [_restore(g, f) for g, f in zip(geom, flags, strict=True)]
        return type(geom)(*items) if hasattr(geom, "_fields") else tuple(items)
    if hasattr(geom, "setflags") and not flags:
        geom.setflags(write=False)
    return geom


def start(entry: str, *args: Any) -> subprocess.Popen | None:
    """Run ``entry`` (``"module:function"``) on ``args`` in a new process, to compile what it
    calls into Numba's disk cache (module docstring); None where it does not start: one core,
    or no core free beside this process (the machine's other work, as the figure pool judges
    it; ``ADAPTARM_PREWARM=1`` starts it all the same), already started here,
    ``ADAPTARM_PREWARM=0``, or the process cannot be made."""
    mode = os.environ.get("ADAPTARM_PREWARM", "").strip()
    if mode == "0" or usable_cores() < 2:
        return None
    if mode != "1" and usable_cores() - 1.0 - others_busy() < 0.5:
        return None  # no core free beside this process (a parallel test run, a sweep)
    with _LOCK:
        if entry in _STARTED:
            return None
        _STARTED.add(entry)
        try:
            payload = pickle.dumps((entry, _flags(args), args))
            proc = subprocess.Popen(
                [sys.executable, "-m", "adaptarm.jit.prewarm"],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        except (OSError, pickle.PicklingError, TypeError, ValueError, AttributeError):
            return None
        if not _RUNNING:
            atexit.register(stop)
        _RUNNING.append(proc)
    try:
        assert proc.stdin is not None
        proc.stdin.write(payload)
        proc.stdin.close()
    except OSError:  # it ended already
        pass
    return proc


def stop() -> None:
    """End the second processes this process started that still run."""
    with _LOCK:
        procs, _RUNNING[:] = list(_RUNNING), []
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()


def _main() -> int:
    """The second process: read (entry, flags, args) from stdin and run the entry, at a lower
    priority than the run's own process (it uses a core the run leaves idle, and yields one
    that other work needs)."""
    try:
        os.nice(10)
    except (AttributeError, OSError):
        pass
    try:
        entry, flags, args = pickle.load(sys.stdin.buffer)
        module, _, name = entry.partition(":")
    except (EOFError, pickle.UnpicklingError, ValueError, AttributeError):
        return 2
    from .compile_changes import install as compile_changes

    compile_changes()
    getattr(importlib.import_module(module), name)(*_restore(args, flags))
    return 0


if __name__ == "__main__":  # pragma: no cover - run as the second process
    import gc

    try:
        status = _main()
    except KeyboardInterrupt:
        status = 130
    # what it compiled is in Numba's cache (written and closed): it ends without the
    # interpreter's last collection of the compiler's objects, which would hold the core the
    # run may need for a few tenths of a second more
    gc.freeze()
    sys.exit(status)
