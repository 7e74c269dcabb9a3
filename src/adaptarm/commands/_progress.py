"""A progress bar for single runs (simulated time, rate, ETA) on a terminal.

It appears only on a terminal (stderr is a tty), never with ``--quiet``, and only once a run
has lasted ``DELAY`` seconds (tqdm's ``delay``), so quick runs print nothing. The Python
continuous and sampled loops report progress (:mod:`adaptarm.simulation.progress`); the
compiled loop runs without it.
"""

from __future__ import annotations

import contextlib
import sys
import time

#: seconds a run must last before its bar appears
DELAY = 2.0


class Bar:
    """A :class:`~adaptarm.simulation.progress.ProgressHook` drawing one tqdm bar per run."""

    def __init__(self, desc: str = "simulating", file=None, delay: float | None = None):
        self.desc = desc
        self.file = file if file is not None else sys.stderr
        self.delay = DELAY if delay is None else delay
        self._bar = None
        self._last = 0.0
        self._next = 0.0

    def start(self, duration: float) -> None:
        """A new bar for a run of ``duration`` s (closing the previous run's)."""
        from tqdm import tqdm

        self.close()
        self._bar = tqdm(
            total=round(duration, 6),
            desc=self.desc,
            unit="s",
            file=self.file,
            delay=self.delay,
            dynamic_ncols=True,
            leave=False,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.3g}/{total:.3g} s "
            "[{elapsed}<{remaining}, {rate_fmt}]",
        )
        self._last = 0.0
        self._next = 0.0

    def update(self, t: float) -> None:
        """Advance to simulated time ``t`` (ignored when not ahead; at most 10 redraws/s)."""
        bar = self._bar
        if bar is None or t <= self._last:
            return
        now = time.monotonic()
        if now < self._next:  # at most 10 updates a second: the loops call this often
            return
        self._next = now + 0.1
        bar.update(min(t, bar.total) - self._last)
        self._last = min(t, bar.total)

    def close(self) -> None:
        """Remove the bar (it is not left on the terminal)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def wanted(quiet: bool, stream=None) -> bool:
    """A bar is shown on a terminal unless ``--quiet``."""
    stream = stream if stream is not None else sys.stderr
    return not quiet and hasattr(stream, "isatty") and stream.isatty()


@contextlib.contextmanager
def progress_bar(quiet: bool = False, desc: str = "simulating"):
    """Show a bar for every run inside the block when :func:`wanted`; else do nothing."""
    if not wanted(quiet):
        yield None
        return
    from adaptarm.simulation.progress import reporting

    bar = Bar(desc)
    try:
        with reporting(bar):
            yield bar
    finally:
        bar.close()
