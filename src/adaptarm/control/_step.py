"""The controller's compiled step, generic over one model's kernel set: a template.

Like the simulator's loop (:mod:`adaptarm.simulation.compiled._loop`) this module is written
once, bound to the two-link kernels (the import marked ``KERNELS``), and
:func:`adaptarm.jit.binding.bind` writes a copy with that line pointing at a model's kernels
into the cache folder (:func:`adaptarm.control.compiled.step_module`). Only absolute imports
may appear here.

It holds what a controller does at one sample, whatever runs it:

- :func:`controller_step`: the signals of Eqs. (1)-(3), the regressor Psi (5)-(7) from the
  model's kernel, then the law (Eqs. 14, 17, 18, 23 and the compared laws) into tau and the
  state derivative; on an analytic robot compiled as a function of its own (a first run's
  second process can compile it while the loop compiles) that LLVM inlines into the
  simulator's sample loop and the real-time step (:mod:`adaptarm.realtime._step`), on a URDF
  robot inlined into their Numba IR;
- :func:`loop_controller_step` (:func:`controller_step` compiled on its own) and
  :func:`regressor_grid` (Psi over a time series, for the excitation measure);
- the kernel set's shape: a set of one model size (``SHAPE = (n, p)``) gives the work arrays a
  fixed shape in the compiled frame (:func:`adaptarm.jit.stack.stack_array`), which the loop
  and the real-time step take from here too.

The law is the slot's (the import marked ``LAW``, bound like the kernel set by
:func:`adaptarm.control.compiled.step_module`): the generated module of a law set
(:func:`adaptarm.control.law.slot_source`), whose constants ``L`` (``law.arrays()``) are the
one argument the law's functions read its numbers from.
"""

import sys

from numba import njit

from adaptarm.control.kernels import filter_signals_jit as filter_signals
from adaptarm.jit import llvm_inline
from adaptarm.jit.stack import stack_array
from adaptarm.control._no_law import ALLOCATES, PROBES, law_at, law_point, law_probe_storage, law_probes, law_rate  # LAW
from adaptarm.models.kernels_two_link import coriolis_matrix, friction, gravity, mass_matrix, regressor  # KERNELS

#: Numba's disk cache keys a function on its own file only, not on the files of the kernels it
#: inlines, so only the generated copies (whose file names hash every source they depend on,
#: see adaptarm.jit.binding) are cached; this template itself never is.
_CACHE = __name__ != "adaptarm.control._step"

#: the kernel set's module (models/kernels.py)
_KSET = sys.modules.get(mass_matrix.py_func.__module__)

#: a set whose model has one size says so (``SHAPE = (n, p)``): the sample loop and the real-time
#: step then take their work vectors and matrices from their own stack frame, in shapes fixed when it compiles
#: (:func:`adaptarm.jit.stack.stack_array`), so that the compiler may keep
#: their entries in registers
_SHAPE = getattr(_KSET, "SHAPE", None)
_FIXED = _SHAPE is not None
_N, _P = _SHAPE if _SHAPE is not None else (1, 1)
_stack_Wn = stack_array((33, _N))
_stack_Wp = stack_array((3, _P))
_stack_Wnn = stack_array((3, _N, _N))
_stack_Psi = stack_array((_N, _P))



#: Where the model's kernels allocate nothing (their module says ``ALLOCATES = False``),
#: the loop's plant and controller steps run without Numba's reference counting
#: (``_nrt=False``): the arrays bound inside their inlined kernels would otherwise cost atomic
#: increments in every RK4 stage (measured on the paper arm: 2.5x the plant's time per
#: stage).
_KERNELS_ALLOCATE = (getattr(sys.modules.get(mass_matrix.py_func.__module__), "ALLOCATES", True)
                     or ALLOCATES)  # or the law slot's function allocates (Law.allocates)



#: whether :func:`controller_step` is compiled on its own and inlined by LLVM into each caller
#: (:func:`adaptarm.jit.llvm_inline.inline_into_callers`: the same machine arithmetic as
#: inlined into the loop's Numba IR, the loop's run time unchanged, a shorter first compile):
#: a first run's second process can compile it into Numba's disk cache while the loop compiles
#: (:func:`adaptarm.simulation.compiled.engine.warm_first_run`), and the loop's compile waits
#: for it (:func:`adaptarm.jit.binding.compile_shared`) and loads it. Its options are the
#: sample loop's (no reference counting where the kernels allocate nothing; NumPy's division
#: semantics). Where the kernel set's own functions are what a second process compiles first
#: (its ``prewarm`` hook: a URDF robot's recursions, which the step calls), it is inlined into
#: the loop's Numba IR as before.
_OWN_STEP = not hasattr(_KSET, "prewarm") and llvm_inline.available()


@njit(cache=_CACHE, _nrt=_KERNELS_ALLOCATE, error_model="numpy", **llvm_inline.options(_OWN_STEP))
def controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d, qr_dd, a,
                    Psi, tau, dz, dP_hat, dx_f):
    """One controller evaluation: signals (Eqs. 1-3), the regressor Psi (5-7) at the law's
    point, at its probes if it has any, then the law: tau and x' by the law slot's functions
    (the ``LAW`` line's module, :func:`adaptarm.control.law.slot_source`: a law of the
    :class:`adaptarm.control.Law` interface, or the built-in laws chosen by ``L.law``: the
    paper's law (Eqs. 17, 18, 23), non-adaptive, Slotine-Li, computed torque (14), PD plus
    gravity, composite adaptation and concurrent learning, whose filtered regressor takes
    eleven more regressor evaluations).

    Inputs: measurement q, qd; reference q_d, qd_d, qdd_d; controller state z (n), P_hat (p),
    x_f (m: the filter's states, then the law's own, which concurrent learning's recording
    rule updates in place); ``L`` the law's constants. Outputs, all preallocated: e, ed, r,
    qr_d, qr_dd, a (n), Psi (n, p), tau (n) and the state derivative dz, dP_hat, dx_f.
    Allocates nothing.
    """
    filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, L.c, L.A_f, L.B_f, L.C_f, e, ed, r, qr_d,
                   qr_dd, dx_f)
    # one call site of the (inlined) regressor kernel for every law's Psi, at the law's point:
    # (q, q', q_r', q_r'') of Eqs. (5)-(7); (q, q', q', a) for computed torque; (q, 0, 0, 0)
    # for PD plus gravity, whose G_nom(q) = Psi(q, 0, 0, 0) P_nom
    u, v, w = law_point(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, a, L)
    regressor(q, u, v, w, geom, Psi)
    step = 0.0
    if PROBES:  # a law of the slot evaluates Psi at further points (pruned when none does)
        count, step = law_probes(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, L)
        if count > 0:  # (this law does)
            points, values = law_probe_storage(L)
            for k in range(count):  # one call site
                regressor(points[k, 0], points[k, 1], points[k, 2], points[k, 3], geom,
                          values[k])
    law_rate(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, Psi, z, P_hat, x_f, L, tau, dz,
             dP_hat, dx_f, step)


if _OWN_STEP:
    llvm_inline.inline_into_callers(controller_step)


#: :func:`controller_step` compiled on its own (what ``benchmarks/bench_robots.py`` times one
#: controller step with): where the model's kernels allocate nothing, without reference
#: counting, so the law's fields read from ``L`` cost no atomic increments.
#: ``error_model="numpy"`` (here and on :func:`sample_loop`): a division by zero gives inf or
#: nan instead of a branch to raise at every division; a non-finite state or torque is caught
#: by the loop's guards.
@njit(cache=_CACHE, _nrt=_KERNELS_ALLOCATE, error_model="numpy")
def loop_controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d, qr_dd,
                         a, Psi, tau, dz, dP_hat, dx_f):
    """:func:`controller_step`, compiled on its own."""
    controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d, qr_dd, a,
                    Psi, tau, dz, dP_hat, dx_f)


@njit(cache=_CACHE)
def regressor_grid(q, qd, qr_d, qr_dd, geom, out):
    """Psi(q, q', q_r', q_r'') at every row of the (N, n) inputs into ``out`` (N, n, p): the
    model's regressor kernel over a whole time series in one call (the drift monitor's
    excitation measure reads it)."""
    for k in range(q.shape[0]):
        regressor(q[k], qd[k], qr_d[k], qr_dd[k], geom, out[k])
