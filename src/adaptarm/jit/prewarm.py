"""A kernel set's separately compiled functions compiled in a second process, beside the loop.

A URDF robot's compiled loop calls the robot's recursions (``mass_and_bias``, ``mass_matrix``,
the regressor) as compiled functions of their own: Numba compiles each when the loop's type
inference reaches its call, one after the other in the one process, about 11 s of a first
Panda run. The machine's other cores are idle meanwhile. :func:`start` hands the kernel set's
``prewarm(geom)`` hook (the kernels called from Python with the loop's argument types, in the
reverse of the order in which the loop reaches them) to a new Python process, which compiles
them into Numba's disk cache. When the loop's type inference reaches a call, Numba looks in
that cache first and loads what the second process has finished, or compiles it itself as
before: the compiled code is the same either way (Numba links the cached function's code into
the loop as it links a function it has just compiled).

It starts only for a loop that compiles for the first time (with no cache of it yet), on a
machine with more than one core, and for a kernel set that has the hook; it is stopped when
the process that started it exits. ``ADAPTARM_PREWARM=0`` turns it off.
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

_LOCK = threading.Lock()
_RUNNING: list[subprocess.Popen] = []
#: the kernel modules handed to a second process in this process (once each)
_STARTED: set[str] = set()


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _flags(geom: Any) -> Any:
    """Which arrays of ``geom`` (an array, or a tuple of them) are writable: a pickled array
    comes back writable, and Numba types a read-only array differently."""
    if isinstance(geom, tuple):
        return tuple(_flags(g) for g in geom)
    return bool(getattr(getattr(geom, "flags", None), "writeable", True))


def _restore(geom: Any, flags: Any) -> Any:
    if isinstance(geom, tuple):
        return type(geom)(*(_restore(g, f) for g, f in zip(geom, flags, strict=True)))
    if hasattr(geom, "setflags") and not flags:
        geom.setflags(write=False)
    return geom


def start(kernel_module: str, geom: Any) -> subprocess.Popen | None:
    """Compile ``kernel_module``'s ``prewarm(geom)`` kernels in a new process (module
    docstring); None where it does not start (no hook, one core, already started here,
    ``ADAPTARM_PREWARM=0``, or the process cannot be made)."""
    if os.environ.get("ADAPTARM_PREWARM", "1") == "0" or _usable_cores() < 2:
        return None
    mod = sys.modules.get(kernel_module)
    if mod is None or not callable(getattr(mod, "prewarm", None)):
        return None
    with _LOCK:
        if kernel_module in _STARTED:
            return None
        _STARTED.add(kernel_module)
        try:
            payload = pickle.dumps((kernel_module, _flags(geom), geom))
            proc = subprocess.Popen(
                [sys.executable, "-m", "adaptarm.jit.prewarm"],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        except (OSError, pickle.PicklingError, TypeError, ValueError):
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
    """The second process: read (kernel module, flags, geom) from stdin, compile."""
    try:
        kernel_module, flags, geom = pickle.load(sys.stdin.buffer)
    except (EOFError, pickle.UnpicklingError, ValueError):
        return 2
    from .inline_copy import install as fast_inline_copy
    from .ir_analyses import install as fast_ir_analyses
    from .llvm_dce import install as llvm_dce

    fast_inline_copy()
    fast_ir_analyses()
    llvm_dce()
    importlib.import_module(kernel_module).prewarm(_restore(geom, flags))
    return 0


if __name__ == "__main__":  # pragma: no cover - run as the second process
    try:
        sys.exit(_main())
    except KeyboardInterrupt:
        sys.exit(130)
