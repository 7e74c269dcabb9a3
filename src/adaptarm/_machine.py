"""How much of the machine is free: its usable cores, and the cores its other work keeps busy.

The figure pool and the first compile's second process start further processes only where a
core is free beside the command's own work, judged here.
"""

from __future__ import annotations

import os
import time


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on every platform
        return os.cpu_count() or 1


def cpu_times() -> tuple[float, float] | None:
    """(idle, total) CPU time of the machine so far, in clock ticks (the ``cpu`` line of
    ``/proc/stat``: idle and iowait; user to steal), or None where there is none."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        ticks = [float(v) for v in fields[1:9]]
    except (OSError, ValueError):
        return None
    if not fields or fields[0] != "cpu" or len(ticks) < 5:
        return None
    return ticks[3] + ticks[4], sum(ticks)


#: processes this one started to help it (the figure pool's first worker): their CPU time,
#: and that of the processes they start, is the command's own work, not the machine's other
#: work (:func:`others_busy`)
_HELPERS: set[int] = set()


def add_helper(pid: int) -> None:
    """Count process ``pid`` (and the processes it starts) as this command's own work."""
    _HELPERS.add(pid)


def remove_helper(pid: int) -> None:
    """Process ``pid`` has ended (:func:`add_helper`)."""
    _HELPERS.discard(pid)


def _proc_ticks(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far, in clock ticks (``/proc/PID/stat``),
    or None where it cannot be read (ended, not Linux)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()  # (after the command's name)
        return float(rest[11]) + float(rest[12])
    except (OSError, IndexError, ValueError):
        return None


def _children(pid: int) -> list[int]:
    """The processes ``pid`` started (``/proc/PID/task/PID/children``; none where unknown)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except (OSError, ValueError):
        return []


def helper_ticks() -> dict[int, float]:
    """CPU time so far (clock ticks) of each helper process and each process it started."""
    out: dict[int, float] = {}
    for pid in list(_HELPERS):
        for p in (pid, *_children(pid)):
            ticks = _proc_ticks(p)
            if ticks is not None:
                out[p] = ticks
    return out


def mark() -> None:
    """Start the window over which :func:`others_busy` judges the machine (when this module
    is loaded, early in a command)."""
    global _SINCE
    _SINCE = (time.monotonic(), time.process_time(), cpu_times(), helper_ticks())


_SINCE: tuple[float, float, tuple[float, float] | None, dict[int, float]] = (0.0, 0.0, None, {})
mark()

#: the shortest window :func:`others_busy` looks over, s (the clock ticks are 10 ms apart),
#: and the longest: an older start (a long-lived process) is moved to now
MIN_WINDOW_S = 0.1
MAX_WINDOW_S = 2.0


def others_busy() -> float:
    """How many cores the machine's other work kept busy since :func:`mark`, over
    :data:`MIN_WINDOW_S` to :data:`MAX_WINDOW_S` (waited for where the window is shorter, begun
    anew where it is longer): the machine's busy CPU time (all its CPUs, as ``/proc/stat``
    counts them) less this process's own, per second. A window of this command's own time,
    not the load average, which still holds a command that ended seconds ago (``adaptarm
    paper`` run twice in a row), nor an instant's count of running threads, which misses a
    process that is busy but waiting for a moment (as a parallel test run's other worker
    does). The command's own helper processes (:func:`add_helper`: the figure pool's workers)
    count as its own work."""
    if time.monotonic() - _SINCE[0] > MAX_WINDOW_S:
        mark()
    t0, own0, c0, helpers0 = _SINCE
    if c0 is None:  # (not Linux: no forked workers anyway)
        try:
            return os.getloadavg()[0]
        except (AttributeError, OSError):
            return 0.0
    wait = MIN_WINDOW_S - (time.monotonic() - t0)
    if wait > 0:
        time.sleep(wait)
    c1 = cpu_times()
    wall = time.monotonic() - t0
    if c1 is None or c1[1] <= c0[1] or wall <= 0:
        return 0.0
    busy = (1.0 - (c1[0] - c0[0]) / (c1[1] - c0[1])) * (os.cpu_count() or 1)
    own = (time.process_time() - own0) / wall
    # this command's helpers (a helper started within the window counts from 0)
    helpers = sum(t - helpers0.get(p, 0.0) for p, t in helper_ticks().items())
    own += helpers / _CLOCK_TICKS / wall
    return max(0.0, busy - own)


#: clock ticks per second of /proc's CPU times
_CLOCK_TICKS = float(os.sysconf("SC_CLK_TCK")) if hasattr(os, "sysconf") else 100.0
