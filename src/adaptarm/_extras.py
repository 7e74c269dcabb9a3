"""Optional dependencies ("extras"): a feature whose extra is not installed says so in one line.

The core install (``pip install adaptarm``) runs the two-link studies; ``urdf`` (Pinocchio,
example-robot-data), ``mujoco`` and ``dask`` (dask, distributed) are extras. :func:`require`
imports an extra's module or raises :class:`MissingExtraError`, which the command line prints
as ``adaptarm: error: robot 'panda' needs the urdf extra: pip install "adaptarm[urdf]"`` (exit 2).
"""

from __future__ import annotations

import importlib

from .errors import AdaptarmError


class MissingExtraError(AdaptarmError):
    """A feature needs an optional dependency that is not installed."""


def missing(extra: str, what: str) -> MissingExtraError:
    """The one-line error for ``what`` (e.g. ``"robot 'panda'"``) needing ``extra``."""
    return MissingExtraError(f'{what} needs the {extra} extra: pip install "adaptarm[{extra}]"')


def require(module: str, extra: str, what: str):
    """Import and return ``module``; if it is not installed, raise :class:`MissingExtraError`
    naming ``extra`` and ``what`` needs it.

    A ``ModuleNotFoundError`` for some other module (a broken install, not a missing extra)
    propagates.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        root = module.split(".")[0]
        if exc.name is None or exc.name.split(".")[0] == root:
            raise missing(extra, what) from None
        raise


__all__ = ["MissingExtraError", "missing", "require"]
