"""The options the study commands (``adaptarm sweep``, ``adaptarm compare``) share: where the
runs go (backend, workers, Dask scheduler), resuming, progress bar and figures."""

from __future__ import annotations

#: |e| bound (rad) of the recovery time after a change: ``adaptarm compare``'s default
#: ``recovery_threshold``, and ``adaptarm run --recovery-threshold``'s
RECOVERY_THRESHOLD = 0.02


def add_study_options(p) -> None:
    """Add ``--backend``, ``--workers``, ``--scheduler``, ``--connect-timeout``, ``--resume``,
    ``--no-progress`` and ``--no-plots`` to the argparse parser ``p``."""
    p.add_argument(
        "--backend",
        choices=("local", "dask"),
        default="local",
        help="local processes (default) or an existing Dask cluster",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes, at most one per chunk (default: number of CPUs)",
    )
    p.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT")
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the Dask scheduler and its first worker (default 10)",
    )
    p.add_argument("--resume", action="store_true", help="run only the chunks not yet written")
    p.add_argument(
        "--no-progress",
        "--quiet",
        action="store_true",
        dest="no_progress",
        help="no progress bar (--quiet, as run and paper say it)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
