"""Figures drawn in worker processes while the command goes on.

A command that writes figures (``adaptarm paper``, ``adaptarm run``) opens a
:class:`FigurePool` before it simulates: its workers import Matplotlib and load the fonts on the
other cores meanwhile, and then draw the figures and the animation side by side, each figure in
one worker (a figure is independent of the others). Where processes cannot be forked (Windows,
macOS's default), with one usable core, on a busy machine (:func:`default_workers`), or with
``ADAPTARM_FIGURE_WORKERS=1``, each job runs in the calling process as it is submitted: the
same files, one after the other.

A job's exception is raised again by :meth:`Job.result` (an adaptarm error keeps its one-line
message).
"""

from __future__ import annotations

import multiprocessing
import os
import sys

#: at most this many worker processes (figures are few; more would only compete)
MAX_WORKERS = 4


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on every platform
        return os.cpu_count() or 1


def default_workers() -> int:
    """Worker processes a pool uses: ``ADAPTARM_FIGURE_WORKERS`` where set (a positive
    integer), else the usable cores, at most :data:`MAX_WORKERS`; 1 (no workers: jobs run in
    the calling process) where processes cannot be forked or the machine is busy (its load
    average over the last minute leaves less than one core free: each worker loads
    Matplotlib itself, which only pays on idle cores)."""
    raw = os.environ.get("ADAPTARM_FIGURE_WORKERS", "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            from .errors import AdaptarmError

            raise AdaptarmError(f"ADAPTARM_FIGURE_WORKERS must be a positive integer, got {raw!r}")
        return n if _can_fork() else 1
    if not _can_fork():
        return 1
    cores = _usable_cores()
    try:
        busy = os.getloadavg()[0]
    except (AttributeError, OSError):
        busy = 0.0
    if busy + 1.0 > cores:  # the cores are taken: workers would only compete for them
        return 1
    return max(1, min(MAX_WORKERS, cores))


def _can_fork() -> bool:
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _warm() -> None:
    """A worker's start: Matplotlib, its fonts and adaptarm's figure modules, loaded once."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from . import animate, plots, style  # noqa: F401

    with style.context():
        fig = Figure(figsize=(1, 1))
        ax = fig.add_subplot()
        ax.plot([0, 1], [0, 1], label="x")
        ax.set_xlabel("t [s]")
        ax.legend()
        FigureCanvasAgg(fig).draw()


class Job:
    """A submitted job: :meth:`result` waits for it and returns what it returned."""

    def __init__(self, future=None, value=None, error: BaseException | None = None):
        self._future, self._value, self._error = future, value, error

    def result(self):
        """What the job returned (its exception raised again)."""
        if self._future is not None:
            return self._future.result()
        if self._error is not None:
            raise self._error
        return self._value


class FigurePool:
    """Worker processes that draw figures (a context manager).

    Parameters
    ----------
    enabled : bool
        False: no workers at all (a command run with ``--no-plots``).
    workers : int, optional
        Default :func:`default_workers`.
    """

    def __init__(self, enabled: bool = True, workers: int | None = None):
        self.workers = (default_workers() if workers is None else int(workers)) if enabled else 1
        self._executor = None
        if self.workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            self._executor = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=_warm,
            )
            # start every worker now, so that each loads Matplotlib while the caller simulates
            for _ in range(self.workers):
                self._executor.submit(os.getpid)

    def submit(self, fn, *args, **kwargs) -> Job:
        """Run ``fn(*args, **kwargs)`` in a worker (in this process without workers)."""
        if self._executor is None:
            try:
                return Job(value=fn(*args, **kwargs))
            except Exception as exc:  # raised again by Job.result, as a worker's would be
                return Job(error=exc)
        return Job(future=self._executor.submit(fn, *args, **kwargs))

    def close(self, cancel: bool = False) -> None:
        """Wait for the workers to finish (``cancel``: drop the jobs not yet started)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=cancel)
            self._executor = None

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)


def wait_all(jobs) -> list:
    """The results of ``jobs`` in their order; every job is waited for, and the first error
    is raised once all have ended (no worker still writes into a folder being removed)."""
    out, first = [], None
    for job in jobs:
        try:
            out.append(job.result())
        except Exception as exc:
            out.append(None)
            first = first or exc
    if first is not None:
        raise first
    return out


__all__ = ["FigurePool", "Job", "wait_all", "default_workers"]
