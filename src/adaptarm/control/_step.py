"""The controller's compiled step, generic over one model's kernel set: a template.

Like the simulator's loop (:mod:`adaptarm.simulation.compiled._loop`) this module is written
once, bound to the two-link kernels (the import marked ``KERNELS``), and
:func:`adaptarm.jit.binding.bind` writes a copy with that line pointing at a model's kernels
into the cache folder (:func:`adaptarm.control.compiled.step_module`). Only absolute imports
may appear here.

It holds what a controller does at one sample, whatever runs it:

- :func:`controller_step`: the signals of Eqs. (1)-(3), the regressor Psi (5)-(7) from the
  model's kernel, then the law (Eqs. 14, 17, 18, 23 and the compared laws) into tau and the
  state derivative; the simulator's sample loop and the real-time step
  (:mod:`adaptarm.realtime._step`) inline it;
- :func:`loop_controller_step` (:func:`controller_step` compiled on its own) and
  :func:`regressor_grid` (Psi over a time series, for the excitation measure);
- the kernel set's shape: a set of one model size (``SHAPE = (n, p)``) gives the work arrays a
  fixed shape in the compiled frame (:func:`adaptarm.jit.stack.stack_array`), which the loop
  and the real-time step take from here too.

Its law kernels are :mod:`adaptarm.control.kernels`: a law packs its numbers as one
``LawArrays`` namedtuple ``L`` (``law.arrays()``), and :func:`controller_step` hands the law
kernels the fields they read (at most 30 arguments per call: CPython compiles longer calls to a
star-args call, which Numba cannot inline).
"""

import sys

from numba import njit

from adaptarm.control.kernels import adaptive_law_jit as adaptive_law
from adaptarm.control.kernels import computed_torque_jit as computed_torque
from adaptarm.control.kernels import ct_acceleration_jit as ct_acceleration
from adaptarm.control.kernels import filter_signals_jit as filter_signals
from adaptarm.control.kernels import momentum_probes_jit as momentum_probes
from adaptarm.control.kernels import pd_gravity_jit as pd_gravity
from adaptarm.control.kernels import prediction_law_jit as prediction_law
from adaptarm.control.kernels import LAW_COMPOSITE, LAW_COMPUTED_TORQUE, LAW_PD_GRAVITY
from adaptarm.jit.stack import stack_array
from adaptarm.control._no_law import ALLOCATES, USER, law_at, user_point, user_rate  # LAW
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



@njit(cache=_CACHE, inline="always")
def controller_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, L, e, ed, r, qr_d, qr_dd, a,
                    Psi, tau, dz, dP_hat, dx_f):
    """One controller evaluation: signals (Eqs. 1-3), regressor Psi (5-7), then the law by
    ``L.law``: tau and x' of Eqs. (17), (18), (23) (the paper's law, non-adaptive, Slotine-Li),
    of computed torque (14), of PD plus gravity, or of composite adaptation / concurrent
    learning (their filtered regressor from eleven more regressor evaluations into ``L.work``,
    :func:`adaptarm.control.kernels.prediction_law`).

    Inputs: measurement q, qd; reference q_d, qd_d, qdd_d; controller state z (n), P_hat (p),
    x_f (m: the filter's states, then the law's own, which concurrent learning's recording
    rule updates in place); ``L`` the law's LawArrays. Outputs, all preallocated: e, ed, r,
    qr_d, qr_dd, a (n), Psi (n, p), tau (n) and the state derivative dz, dP_hat, dx_f.
    Allocates nothing.
    """
    filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, L.c, L.A_f, L.B_f, L.C_f, e, ed, r, qr_d,
                   qr_dd, dx_f)
    if USER:
        # a law of the Law interface (adaptarm.control.law): its regressor point, one call
        # site of the regressor kernel, then its function (the LAW line's module)
        u, v, w = user_point(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, a)
        regressor(q, u, v, w, geom, Psi)
        user_rate(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, Psi, z, P_hat, x_f, L, tau, dz,
                  dP_hat, dx_f)
    else:
        law = L.law
        # one call site of the (inlined) regressor kernel for every law's Psi: the arguments
        # (q, q', q_r', q_r'') of Eqs. (5)-(7); (q, q', q', a) for computed torque; (q, 0, 0, 0)
        # for PD plus gravity, whose G_nom(q) = Psi(q, 0, 0, 0) P_nom
        u = qd
        v = qr_d
        w = qr_dd
        if law == LAW_COMPUTED_TORQUE:
            ct_acceleration(qdd_d, e, ed, L.Kp, L.Kv, a)
            v = qd
            w = a
        elif law == LAW_PD_GRAVITY:
            for i in range(a.shape[0]):
                a[i] = 0.0
            u = a
            v = a
            w = a
        regressor(q, u, v, w, geom, Psi)
        if law == LAW_COMPUTED_TORQUE:
            computed_torque(Psi, r, P_hat, L.A_hat_inv, tau, dz, dP_hat)
        elif law == LAW_PD_GRAVITY:
            pd_gravity(Psi, e, ed, r, P_hat, L.A_hat_inv, L.Kp, L.Kv, tau, dz, dP_hat)
        elif law >= LAW_COMPOSITE:
            n = q.shape[0]
            p = P_hat.shape[0]
            np_ = n * p
            wk = L.work
            oz = 12 * np_ + p * p + 2 * p
            s = momentum_probes(q, qd, wk, oz)
            for k in range(11):  # the evaluations of prediction_terms, one call site
                o = oz + 3 * k * n
                regressor(wk[o:o + n], wk[o + n:o + 2 * n], wk[o + n:o + 2 * n],
                          wk[o + 2 * n:o + 3 * n], geom, wk[k * np_:(k + 1) * np_].reshape((n, p)))
            mf = L.A_f.shape[0]
            prediction_law(Psi, r, z, P_hat, x_f[mf:], dx_f[mf:], s, L, tau, dz, dP_hat)
        else:
            # g_x = 0: the work's g_x slot, which only the prediction-error laws ever write
            n = q.shape[0]
            p = P_hat.shape[0]
            og = 12 * n * p + p * p + p
            adaptive_law(Psi, r, z, P_hat, L.A_hat_inv, L.K, L.Ki, L.gamma_mode, L.Gamma, L.robust,
                         L.robust_gain, L.P_hat0, L.lower, L.upper, L.eps, L.width, L.windup,
                         L.torque_limit, L.work[og:og + p], tau, dz, dP_hat)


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
