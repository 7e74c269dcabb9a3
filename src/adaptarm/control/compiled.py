"""The controller's compiled step bound to a model's kernel set.

:func:`step_module` gives :mod:`adaptarm.control._step` (the controller's step, the regressor
over a series) bound to a model's kernels by :func:`adaptarm.jit.binding.bind`: what the
simulator's loop and the real-time controller's step inline at each sample.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..jit.binding import bind, compile_shared, first_call, kernel_module
from ..models.kernels import KernelSet, kernels_for


def law_slot(law) -> tuple[str, str]:
    """(the law slot's module, the tag of the modules bound to it) of a controller or law
    class: a law of the :class:`adaptarm.control.Law` interface has a generated slot of its
    own (:func:`adaptarm.control.law.slot_module`), tagged with its name and digest; a built-in
    law has its set's (:data:`adaptarm.control.catalogue.BUILTIN_LAW_SETS`), the first set's
    (that of None and of the controllers outside the Law interface) untagged, the others tagged
    as a law's."""
    from .catalogue import BUILTIN_LAW_SETS
    from .law import Law, slot_module

    cls = law if isinstance(law, type) else type(law)
    if law is None or not issubclass(cls, Law):
        return slot_module(BUILTIN_LAW_SETS[0]).__name__, ""
    classes = cls.law_set()
    mod = slot_module(classes)
    if classes == BUILTIN_LAW_SETS[0]:
        return mod.__name__, ""
    return mod.__name__, mod.__name__.removeprefix("adaptarm_law_")


def step_module(kernels: KernelSet | str, *, announce: bool = True, law=None):
    """The controller's step template bound to a kernel set (once per process).

    Parameters
    ----------
    kernels : KernelSet or str
        The model's kernel set (:func:`adaptarm.models.kernels.kernels_for`) or its module.
    announce : bool
        Say once on stderr that it compiles, on a cold cache (the simulator's loop, which
        inlines it, says so for both).
    law : Controller or type, optional
        The law it runs: a law of the :class:`adaptarm.control.Law` interface binds the
        template's ``LAW`` line to its slot (:func:`law_slot`); None or a built-in law: the
        built-in laws' slot.

    Returns
    -------
    module
        The generated module: ``controller_step``, ``loop_controller_step``,
        ``regressor_grid``.
    """
    from . import _step

    slot, tag = law_slot(law)
    mod = bind(
        _step,
        kernels,
        "step",
        extra={"LAW": slot},
        tag=tag,
        announce="the controller step" if announce else None,
    )
    # a loop's first compile waits for the step where a second process compiles it
    compile_shared(mod, mod.controller_step)
    return mod


def controller_step_for(model, law=None):
    """The compiled ``controller_step`` of ``model``'s kernel set, to be called on its own
    (``loop_controller_step``: the step inlined into a function optimised on its own; the
    step itself is compiled to be inlined into its callers).

    Signature: ``controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r,
    qr_d, qr_dd, a, Psi, tau, dz, dP_hat, dx_f)`` with ``L = law.arrays()``, every output
    preallocated; ``geom`` is ``kernels_for(model).geometry(model)``.

    Raises
    ------
    ModelError
        The model has no compiled kernels.
    """
    ks = kernels_for(model)
    if ks is None:
        raise ModelError(f"robot model {type(model).__name__} has no compiled kernels")
    return step_module(ks, law=law).loop_controller_step


def regressor_series(kernels, geom, q, qd, qr_d, qr_dd, n: int, p: int, *, step: int = 4096):
    """Psi(q, q', q_r', q_r'') of a kernel set at every row of the (N, n) series, by its
    compiled ``regressor_grid``, in chunks of ``step`` rows: yields (a, b, Psi[a:b]) with
    Psi (b - a, n, p), a view of a buffer the next chunk overwrites.

    The series are copied into writable chunks first, so that the compiled regressor has the
    argument types of the closed loop's call (a Result's arrays are read-only, and a read-only
    argument would compile a URDF robot's regressor a second time: some 5 s of a first Panda
    run)."""
    N = np.shape(q)[0]
    mod = step_module(kernels, announce=False)
    grid = mod.regressor_grid
    what = ("the regressor over the run", kernel_module(kernels))
    buf = np.empty((min(N, step), n, p))
    ins = np.empty((4, min(N, step), n))
    for a in range(0, N, step):
        b = min(N, a + step)
        for j, x in enumerate((q, qd, qr_d, qr_dd)):
            ins[j, : b - a] = x[a:b]
        with first_call(mod, grid, announce=what):  # a cold cache: one process compiles it
            grid(
                ins[0, : b - a],
                ins[1, : b - a],
                ins[2, : b - a],
                ins[3, : b - a],
                geom,
                buf[: b - a],
            )
        yield a, b, buf[: b - a]


__all__ = ["step_module", "controller_step_for", "law_slot", "regressor_series"]
