"""Figures drawn in worker processes while the command goes on.

A command that writes figures (``adaptarm paper``, ``adaptarm run``) opens a
:class:`FigurePool` before it simulates: its first worker imports Matplotlib and loads the fonts
on another core meanwhile, and the further workers are forked from it once it has (Matplotlib
is loaded once, not once per worker); they then draw the figures and the animation side by
side, each figure in one worker (a figure is independent of the others). Where processes
cannot be forked (Windows, macOS's default), with one usable core, on a busy machine
(:func:`default_workers`), or with ``ADAPTARM_FIGURE_WORKERS=1``, each job runs in the
calling process as it is submitted: the same files, one after the other.

A job's exception is raised again by :meth:`Job.result` (an adaptarm error keeps its one-line
message).
"""

from __future__ import annotations

import gc
import os
import sys

from ._machine import add_helper, remove_helper
from ._machine import cpu_times as _cpu_times  # noqa: F401  (tests read it here)
from ._machine import mark as mark
from ._machine import others_busy as _others_busy
from ._machine import usable_cores as _usable_cores

#: at most this many worker processes (figures are few; more would only compete)
MAX_WORKERS = 4


def default_workers() -> int:
    """Worker processes a pool uses: ``ADAPTARM_FIGURE_WORKERS`` where set (a positive
    integer), else the usable cores, at most :data:`MAX_WORKERS`; 1 (no workers: jobs run in
    the calling process) where processes cannot be forked or the machine is busy (its other
    work, :func:`_others_busy`, leaves less than half a core free beside the command's own:
    the workers' forks and the jobs' pickles would then compete with its drawing, as on a
    test machine running other work)."""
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
    if cores < 2 or cores - 1.0 - _others_busy() < 0.5:  # no core free for a worker
        return 1
    return max(1, min(MAX_WORKERS, cores))


def _can_fork() -> bool:
    import multiprocessing

    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _warm() -> None:
    """A worker's start: Matplotlib, its fonts (the animation's monospace too), the PNG
    writer and the modules its jobs use (adaptarm's figure modules, the excitation the
    parameter figure shades, the Result the jobs unpickle), loaded once."""
    import io

    from matplotlib.figure import Figure

    from . import animate, plots, style  # noqa: F401
    from .analysis import excitation  # noqa: F401
    from .simulation import result  # noqa: F401

    with style.context():
        fig = Figure(figsize=(1, 1))
        ax = fig.add_subplot()
        ax.plot([0, 1], [0, 1], label="x")
        ax.set_xlabel("t [s]")
        ax.legend()
        fig.text(0.5, 0.5, "t = 0.00 s", family="monospace")
        fig.savefig(io.BytesIO(), format="png", dpi=style.DPI)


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


class _Workers:
    """``n`` worker processes, each serving jobs on a pipe of its own: the first is forked from
    the caller and warmed (:func:`_warm`), the others are forked from it then, so that each
    starts with Matplotlib loaded. A thread of the caller hands each job to a worker that is
    free and sets its future when the worker answers."""

    def __init__(self, n: int):
        import threading
        from collections import deque
        from multiprocessing.connection import Pipe

        ends = [Pipe(duplex=True) for _ in range(n)]
        wake_r, wake_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            stream.flush()
        pid = os.fork()
        if pid == 0:  # the first worker (it never returns into the caller's code)
            try:
                gc.freeze()  # no collection here scans (and so copies) the caller's objects
                os.close(wake_r)
                os.close(wake_w)
                for mine, _ in ends:
                    mine.close()
                _first_worker([theirs for _, theirs in ends])
            finally:
                os._exit(0)
        self._pid = pid
        add_helper(pid)  # its work (and its forks') is this command's own, not other work
        for _, theirs in ends:
            theirs.close()
        self._conns = [mine for mine, _ in ends]
        self._wake_r, self._wake_w = wake_r, wake_w
        self._lock = threading.Lock()
        self._queue: deque = deque()
        self._busy: dict = {}  # conn -> future of the job it runs
        self._stopping = False
        self._ended = False  # the thread has returned: no job is run any more
        self._thread = threading.Thread(target=self._dispatch, name="adaptarm-figures", daemon=True)
        self._thread.start()

    def submit(self, fn, args, kwargs):
        from concurrent.futures import Future

        future: Future = Future()
        with self._lock:
            if self._stopping:
                raise RuntimeError("the figure pool is closed")
            if self._ended:  # every worker has ended
                future.set_exception(_broken())
                return future
            self._queue.append((future, (fn, args, kwargs)))
        os.write(self._wake_w, b"j")
        return future

    def _dispatch(self) -> None:
        from multiprocessing.connection import Connection, wait
        from typing import cast

        live = list(self._conns)
        while True:
            with self._lock:
                idle = [c for c in live if c not in self._busy]
                while idle and self._queue:
                    future, job = self._queue.popleft()
                    if not future.set_running_or_notify_cancel():
                        continue
                    conn = idle.pop()
                    try:
                        conn.send(job)
                    except Exception as exc:  # the job does not pickle, or the worker ended
                        future.set_exception(exc)
                        continue
                    self._busy[conn] = future
                if not live or (self._stopping and not self._queue and not self._busy):
                    for future, _ in self._queue:  # no worker is left to run them
                        if future.set_running_or_notify_cancel():
                            future.set_exception(_broken())
                    self._queue.clear()
                    self._ended = True
                    return
            ready = wait([*live, self._wake_r])
            for ready_one in ready:
                if ready_one == self._wake_r:
                    os.read(self._wake_r, 4096)
                    continue
                r = cast(Connection, ready_one)  # one of the workers' pipes (live)
                try:
                    ok, value = r.recv()
                except (EOFError, OSError):
                    live.remove(r)
                    with self._lock:
                        future = self._busy.pop(r, None)
                    if future is not None:
                        future.set_exception(_broken())
                    continue
                with self._lock:
                    future = self._busy.pop(r)
                (future.set_result if ok else future.set_exception)(value)

    def close(self, cancel: bool = False) -> None:
        with self._lock:
            self._stopping = True
            if cancel:
                for future, _ in self._queue:
                    future.cancel()
                self._queue.clear()
        os.write(self._wake_w, b"s")
        self._thread.join()
        for conn in self._conns:
            conn.close()  # each worker reads the end of its pipe and ends
        os.waitpid(self._pid, 0)  # the first worker waits for the others
        remove_helper(self._pid)
        os.close(self._wake_r)
        os.close(self._wake_w)


def _broken():
    from .errors import AdaptarmError

    return AdaptarmError("a figure worker ended before it finished its figure")


def _first_worker(conns) -> None:
    """The first worker: warm, fork the others from here, serve, then wait for them."""
    _warm()
    gc.freeze()  # (Matplotlib's objects too, for the workers forked from here)
    children = []
    for k in range(1, len(conns)):
        pid = os.fork()
        if pid == 0:
            try:
                for j, conn in enumerate(conns):
                    if j != k:
                        conn.close()
                _serve(conns[k])
            finally:
                os._exit(0)
        children.append(pid)
    for conn in conns[1:]:
        conn.close()
    try:
        _serve(conns[0])
    finally:
        for pid in children:
            os.waitpid(pid, 0)


def _serve(conn) -> None:
    """Run the jobs that arrive on ``conn`` and answer each (True, value) or (False, error),
    until the caller closes its end."""
    while True:
        try:
            fn, args, kwargs = conn.recv()
        except (EOFError, OSError):
            return
        try:
            reply = (True, fn(*args, **kwargs))
        except BaseException as exc:  # raised again by the caller's Job.result
            reply = (False, exc)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception as exc:  # the value or the error does not pickle
            conn.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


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
            # started now, so that Matplotlib is loaded while the caller simulates
            self._executor = _Workers(self.workers)

    def submit(self, fn, *args, **kwargs) -> Job:
        """Run ``fn(*args, **kwargs)`` in a worker (in this process without workers)."""
        if self._executor is None:
            try:
                return Job(value=fn(*args, **kwargs))
            except Exception as exc:  # raised again by Job.result, as a worker's would be
                return Job(error=exc)
        return Job(future=self._executor.submit(fn, args, kwargs))

    def close(self, cancel: bool = False) -> None:
        """Wait for the workers to finish (``cancel``: drop the jobs not yet started)."""
        if self._executor is not None:
            self._executor.close(cancel=cancel)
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
