"""Compiled (Numba) closed loops.

- :func:`simulate_compiled`: the sampled-data closed loop of
  :func:`adaptarm.simulation.sampled.simulate_sampled` in compiled code, same Result;
- :func:`loop_module`: the loop bound to a model's kernel set;
- :func:`kernels_for`, :func:`register_kernels`: a model's kernel set, and giving another
  analytic model one.

Batches of runs are :func:`adaptarm.batch.run_batch`; the controller's step for a real-time
loop is :func:`adaptarm.control.compiled.controller_step_for`. Compilation is cached on disk
(generated modules live in :func:`adaptarm.jit.binding.cache_dir`).
"""

from __future__ import annotations

from .engine import kernels_for as kernels_for
from .engine import loop_module as loop_module
from .engine import register_kernels as register_kernels
from .engine import simulate_compiled as simulate_compiled

__all__ = ["simulate_compiled", "loop_module", "kernels_for", "register_kernels"]
