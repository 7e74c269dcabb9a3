"""Where the chunks of a sweep run: processes on this machine, or a Dask cluster.

A backend is a context manager with ``map_unordered(fn, payloads)``, which yields
``fn(payload)`` for every payload as each finishes (in any order). ``fn`` must be an importable
top-level function (it is pickled by reference) and its results must not depend on where it
ran, so every backend gives the same table. A backend whose ``map_unordered`` takes the
payloads lazily, holding only a few at a time, says so by ``lazy = True``.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import AdaptarmError


class BackendError(AdaptarmError):
    """A backend cannot be started or reached."""


def _worker_init(parent_pid: int) -> None:
    """Set up a worker process: leave Ctrl-C to the parent (which cancels the queued chunks
    and keeps the finished ones), end when the parent ends, ``kill -9`` included, and end
    quickly once the pool is shut down."""
    import atexit
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)
    # a worker has nothing left to do at exit (its results went to the parent): end without
    # the interpreter's teardown of the compiled-code modules (a few tenths of a second)
    atexit.register(os._exit, 0)


def die_with_parent(parent_pid: int, *, poll_s: float = 0.25) -> None:
    """End this process as soon as process ``parent_pid`` (its parent) is gone.

    On Linux the kernel sends SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``), even
    while the worker is inside compiled code that holds the GIL. Everywhere, a daemon thread
    also polls ``os.getppid()``: a parent's death re-parents the worker, so its parent pid
    changes. A parent that died before this call is caught by the first check. (The kernel's
    notion of parent is the thread that started the worker: :class:`LocalBackend` starts them
    from the thread that maps the chunks, which outlives its pool.)

    Parameters
    ----------
    parent_pid : int
        The pid of the parent, taken in the parent (``os.getpid()`` there).
    poll_s : float
        Seconds between two looks at the parent pid.
    """
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="adaptarm-parent-watch", daemon=True).start()


#: payloads a :class:`LocalBackend` keeps submitted per worker
IN_FLIGHT = 3


class LocalBackend:
    """Worker processes on this machine (``spawn`` start: no state inherited from the caller).
    ``map_unordered`` takes its payloads lazily (``lazy = True``), so the caller may hand it
    every chunk at once.

    The processes start with the first ``map_unordered``, never more than it has payloads
    (chunks): a sweep of one chunk runs in the calling process, whatever ``workers`` says.
    Asking for more workers than CPUs starts them (they share the CPUs), and says so on stderr.

    Parameters
    ----------
    workers : int, optional
        Number of processes at most (default: the number of CPUs). ``workers=1`` runs in the
        calling process, without starting any.
    """

    name = "local"
    lazy = True

    def __init__(self, workers: int | None = None):
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise BackendError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        self._pool: cf.ProcessPoolExecutor | None = None
        self._entered = False

    def __enter__(self):
        self._entered = True
        return self

    def __exit__(self, exc_type, exc, tb):
        self._entered = False
        if self._pool is not None:
            # on an interruption do not wait for queued chunks (finished ones are kept); after
            # the last chunk the workers end while the caller writes what they computed (the
            # interpreter joins them when it exits)
            self._pool.shutdown(wait=False, cancel_futures=exc_type is not None)
            self._pool = None
        return False

    def _start(self, n_items: int) -> None:
        """Start the pool for ``n_items`` payloads: ``min(workers, n_items)`` processes (none
        for one: the payload runs here)."""
        import sys

        count = min(self.workers, max(1, n_items))
        cpus = os.cpu_count() or 1
        if self.workers > cpus:
            what = (
                f"starting {count} worker processes (at most one per chunk)"
                if count > 1
                else "one chunk: it runs in this process"
            )
            print(
                f"adaptarm: --workers {self.workers} is more than the {cpus} CPUs; {what}",
                file=sys.stderr,
                flush=True,
            )
        if count > 1:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=count,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )

    def map_unordered(self, fn: Callable[[Any], Any], payloads: Iterable[Any]) -> Iterator[Any]:
        """Yield ``fn(payload)`` for each payload as it finishes (in the caller with 1 worker
        or 1 payload)."""
        it = iter(payloads)
        first = list(itertools.islice(it, IN_FLIGHT * self.workers))
        if self._pool is None and self.workers > 1 and self._entered:
            # fewer payloads than workers only when the first batch took them all
            self._start(len(first))
        if self._pool is None:
            for p in itertools.chain(first, it):
                yield fn(p)
            return
        # payloads taken lazily, a few per worker in flight: the workers never wait for the
        # caller, and only the payloads in flight are held
        pending = {self._pool.submit(fn, p) for p in first}
        try:
            while pending:
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                pending |= {self._pool.submit(fn, p) for p in itertools.islice(it, len(done))}
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()


#: Dask address schemes whose location is HOST:PORT
DASK_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def _dask_address(address) -> str:
    """``address`` if it is a ``SCHEME://HOST:PORT`` Dask scheduler address with a port in
    1..65535, else a one-line :class:`BackendError` naming ``--scheduler``."""
    text = str(address)
    scheme, sep, loc = text.partition("://")
    host, colon, port = loc.rpartition(":")
    if host.startswith("[") and host.endswith("]"):  # IPv6 in brackets
        host = host[1:-1]
    if not sep or scheme not in DASK_SCHEMES or not colon or not host or not port.isdigit():
        raise BackendError(
            f"--scheduler must be a Dask scheduler address such as tcp://HOST:PORT, got {text!r}"
        )
    if not 1 <= int(port) <= 65535:
        raise BackendError(f"--scheduler {text}: the port must be in 1..65535, got {int(port)}")
    return text


def _connect_timeout(timeout) -> float:
    """``timeout`` as finite positive seconds, else a one-line :class:`BackendError`."""
    import math

    try:
        t = float(timeout)
    except (TypeError, ValueError):
        t = math.nan
    if not (math.isfinite(t) and t > 0):
        raise BackendError(
            f"--connect-timeout must be a finite number of seconds > 0, got {timeout!r}"
        )
    return t


async def _handshake(address: str, timeout: float) -> None:
    """Open a Dask comm to ``address`` (its handshake included) and close it."""
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    await comm.close()


class DaskBackend:
    """An existing dask.distributed cluster.

    Entering the backend connects to the scheduler and waits for a worker, both within
    ``timeout`` seconds in all: an address that accepts the connection and never answers, or
    a scheduler without workers, is a one-line :class:`BackendError` after that time, not a
    wait without end.

    Parameters
    ----------
    scheduler : str or distributed.Client
        Scheduler address (``tcp://HOST:PORT``, port in 1..65535) or a connected client.
    timeout : float
        Seconds (finite, > 0) to wait for the scheduler and for its first worker.
    """

    name = "dask"

    def __init__(self, scheduler, *, timeout: float = 10.0):
        from .._extras import require

        require("distributed", "dask", "--backend dask")
        if scheduler is None or (isinstance(scheduler, str) and not scheduler):
            raise BackendError("--backend dask needs --scheduler tcp://HOST:PORT")
        from distributed import Client

        self.scheduler = scheduler if isinstance(scheduler, Client) else _dask_address(scheduler)
        self.timeout = _connect_timeout(timeout)
        self.client = None
        self._own = False

    def __enter__(self):
        import asyncio
        import time

        from distributed import Client

        deadline = time.monotonic() + self.timeout
        if isinstance(self.scheduler, Client):
            self.client = self.scheduler
        else:
            fail = f"--scheduler {self.scheduler}: cannot connect to the Dask scheduler"
            # the handshake of distributed's connect has no deadline of its own: a server that
            # accepts and never answers would hold Client() forever; run it under ours first
            # (in a thread of its own, so a caller inside an event loop can use the backend)
            with cf.ThreadPoolExecutor(1) as pool:
                probe = pool.submit(
                    asyncio.run,
                    asyncio.wait_for(_handshake(self.scheduler, self.timeout), self.timeout),
                )
                try:
                    probe.result()
                except (OSError, TimeoutError, ValueError) as exc:
                    reason = (
                        f"no Dask scheduler answered within {self.timeout:g} s"
                        if isinstance(exc, (TimeoutError, asyncio.TimeoutError))
                        else exc
                    )
                    raise BackendError(f"{fail} ({reason})") from None
            try:
                self.client = Client(self.scheduler, timeout=max(deadline - time.monotonic(), 0.1))
            except (OSError, TimeoutError, ValueError) as exc:
                raise BackendError(f"{fail} ({exc})") from None
            self._own = True
        try:
            self.client.wait_for_workers(1, timeout=max(deadline - time.monotonic(), 0.1))
        except (OSError, TimeoutError) as exc:
            self.__exit__(None, None, None)
            if not isinstance(exc, TimeoutError):  # (a TimeoutError is an OSError)
                raise BackendError(
                    f"--scheduler {self.scheduler}: lost the Dask scheduler ({exc})"
                ) from None
            raise BackendError(
                f"--scheduler {self.scheduler}: the Dask scheduler has no "
                f"worker after {self.timeout:g} s (--connect-timeout); start "
                "workers with dask worker ADDRESS"
            ) from None
        return self

    def __exit__(self, exc_type, exc, tb):
        if self._own and self.client is not None:
            self.client.close()
        self.client = None
        return False

    def map_unordered(self, fn, payloads):
        """Yield ``fn(payload)`` for each payload as the cluster finishes it."""
        from distributed import as_completed

        futures = self.client.map(fn, list(payloads), pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            self.client.cancel(futures)


def make_backend(name: str, *, workers: int | None = None, scheduler=None, timeout: float = 10.0):
    """``local`` or ``dask`` backend by name; ``timeout`` is checked whichever is chosen, so a
    nonsense ``--connect-timeout`` is never accepted silently."""
    timeout = _connect_timeout(timeout)
    if name == "local":
        return LocalBackend(workers)
    if name == "dask":
        return DaskBackend(scheduler, timeout=timeout)
    raise BackendError(f"--backend must be 'local' or 'dask', got {name!r}")


__all__ = ["LocalBackend", "DaskBackend", "BackendError", "make_backend"]
