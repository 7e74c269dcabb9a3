"""Compiled (Numba) closed loops, batches of runs, and the shared controller kernels.

- :func:`simulate_compiled`: the sampled-data closed loop of
  :func:`adaptarm.simulation.sampled.simulate_sampled` in compiled code, same Result.
- :func:`run_batch`: many scenarios that differ in numbers, one compiled call per group.
- :func:`controller_step_for`: the allocation-free controller step (Eqs. 1-3, 5-7, 14, 17,
  18, 23) bound to a model's kernels, for real-time loops; a law packs its numbers for it with
  ``law.arrays()``.
- :func:`register_kernels`: give another analytic model a compiled loop.

Compilation is cached on disk (``numba.njit(cache=True)``; generated loop modules for models
other than the paper's arm live in :func:`adaptarm.simulation.compiled.engine.cache_dir`).
"""

from __future__ import annotations

# Exports load lazily (the engine compiles nothing at import, but importing it pulls in the
# simulation layer, which a plain ``import adaptarm.compiled`` should not pay for).
_LAZY = {
    "flatten_metrics": ".batch", "metric_columns": ".batch", "run_batch": ".batch",
    "kernels_for": ".engine", "loop_module": ".engine",
    "register_kernels": ".engine", "simulate_compiled": ".engine",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def controller_step_for(model):
    """The compiled ``controller_step`` of ``model``'s kernel set (``_loop.controller_step``).

    Signature: ``controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r,
    qr_d, qr_dd, a, Psi, tau, dz, dP_hat, dx_f)`` with ``L = law.arrays()``, every output
    preallocated; ``geom`` is ``kernels_for(model).geometry(model)``.
    """
    from .engine import kernels_for, loop_module

    ks = kernels_for(model)
    if ks is None:
        from ...errors import ModelError

        raise ModelError(f"robot model {type(model).__name__} has no compiled kernels")
    return loop_module(ks).controller_step


__all__ = [
    "simulate_compiled",
    "run_batch",
    "flatten_metrics",
    "metric_columns",
    "controller_step_for",
    "kernels_for",
    "loop_module",
    "register_kernels",
]
