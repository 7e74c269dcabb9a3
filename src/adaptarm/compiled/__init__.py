"""Compiled (Numba) closed loops, batches of runs, and the shared controller kernels.

- :func:`simulate_compiled`: the sampled-data closed loop of
  :func:`adaptarm.simulation.sampled.simulate_sampled` in compiled code, same Result.
- :func:`run_batch`: many scenarios that differ in numbers, one compiled call per group.
- :func:`adaptive_step_for`: the allocation-free controller step (Eqs. 1-3, 5-7, 17, 18, 23)
  bound to a model's kernels, for real-time loops; :func:`controller_arrays` packs a
  controller's gains for it.
- :func:`register_kernels`: give another analytic model a compiled loop.

Compilation is cached on disk (``numba.njit(cache=True)``; generated loop modules for models
other than the paper's arm live in :func:`adaptarm.compiled.engine.cache_dir`).
"""

from __future__ import annotations

# Exports load lazily: adaptarm.control imports adaptarm.compiled.laws, and the engine imports
# adaptarm.control, so importing the engine here would be circular.
_LAZY = {
    "flatten_metrics": ".batch", "metric_columns": ".batch", "run_batch": ".batch",
    "controller_arrays": ".engine", "kernels_for": ".engine", "loop_module": ".engine",
    "register_kernels": ".engine", "simulate_compiled": ".engine",
    "unsupported_reason": ".engine",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def adaptive_step_for(model):
    """The compiled ``adaptive_step`` of ``model``'s kernel set (see ``_loop.adaptive_step``).

    Signature: ``adaptive_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, A_hat_inv, K, Ki,
    gamma_mode, Gamma, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, Psi, tau, dz, dP_hat, dx_f)``,
    every output preallocated; ``geom`` is ``kernels_for(model).geometry(model)``.
    """
    from .engine import kernels_for, loop_module

    ks = kernels_for(model)
    if ks is None:
        from ..errors import ModelError

        raise ModelError(f"robot model {type(model).__name__} has no compiled kernels")
    return loop_module(ks).adaptive_step


__all__ = [
    "simulate_compiled",
    "run_batch",
    "flatten_metrics",
    "metric_columns",
    "adaptive_step_for",
    "controller_arrays",
    "kernels_for",
    "loop_module",
    "register_kernels",
    "unsupported_reason",
]
