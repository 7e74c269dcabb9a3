"""The real-time controller's compiled step, generic over one model's kernel set: a template.

Bound like the simulator's loop (:func:`adaptarm.jit.binding.bind`, by
:func:`adaptarm.realtime.step_module`): its ``KERNELS`` import points at the model's kernels and
its ``STEP`` import at the controller's step bound to the same set
(:mod:`adaptarm.control._step`). Only absolute imports may appear here.
"""

from numba import njit

from adaptarm.control.kernels import all_finite_jit as all_finite
from adaptarm.control.kernels import discrete_update_jit as discrete_update
from adaptarm.trajectories import reference_flat
from adaptarm.control._step import controller_step, _FIXED, _N, _P, _stack_Wn, _stack_Psi  # STEP
from adaptarm.models.kernels_two_link import coriolis_matrix, friction, gravity, mass_matrix, regressor  # KERNELS

#: only the generated copies are cached (see :mod:`adaptarm.control._step`)
_CACHE = __name__ != "adaptarm.realtime._step"


@njit(cache=_CACHE)
def realtime_step(t, dt, q, qd, S):
    """The guarded step of :class:`adaptarm.realtime.Controller` in one compiled call.

    Checks the measurement (finite, within the plausible bounds ``S.q_lo``, ``S.q_hi``,
    ``S.qd_lim``), evaluates the reference at t (:func:`adaptarm.trajectories.reference_flat`
    on ``S.traj``, or as the caller put it in ``S.ref``), advances the state over the time
    since the last step by the sampled engines' one discrete update
    (:func:`adaptarm.control.kernels.discrete_update`: x_new = x + dt dx, then the projection
    clip; dt < 0 on the first step: x_new = x), runs :func:`controller_step`
    on x_new into dx_new and tau, clips tau to ``S.torque_limit`` (an empty array: no limit),
    and commits x_new, dx_new to x, dx only when tau and dx_new are finite. ``S`` is one
    structure (:class:`adaptarm.realtime.StepBuffers`) holding every preallocated array and
    the law's ``LawArrays``: one argument to unbox from Python, no views made per call.
    Returns 0 on success (tau in ``S.tau``), 1 for a non-finite measurement, 2 for a
    non-finite torque or state derivative, 3 for a measurement outside its bounds; nothing
    changes unless 0.
    """
    x = S.x
    s = x.shape[0]
    n = S.tau.shape[0]
    p = S.Psi.shape[1]
    if q.shape[0] != n or qd.shape[0] != n:
        return 1
    if not (all_finite(q) and all_finite(qd)):
        return 1
    lo = S.q_lo
    hi = S.q_hi
    lim = S.qd_lim
    for i in range(n):
        if not (lo[i] <= q[i] <= hi[i] and -lim[i] <= qd[i] <= lim[i]):
            return 3
    dx = S.dx
    x_new = S.x_new
    dx_new = S.dx_new
    tau = S.tau
    L = S.L
    ref = S.ref
    T = S.traj
    reference_flat(T[0], T[1], T[2], T[3], T[4], T[5], T[6], t, ref)
    if dt >= 0.0:
        discrete_update(x[:n], x[n:n + p], x[n + p:], dx[:n], dx[n:n + p], dx[n + p:], dt,
                        L.robust, L.lower, L.upper, x_new[:n], x_new[n:n + p], x_new[n + p:])
    else:
        for k in range(s):
            x_new[k] = x[k]
    e, ed, r, qr_d, qr_dd, a, Psi = S.e, S.ed, S.r, S.qr_d, S.qr_dd, S.a, S.Psi
    if _FIXED:  # the workspace in this call's frame (see sample_loop; the caller checks SHAPE)
        Wn = _stack_Wn()
        e, ed, r, qr_d, qr_dd, a = Wn[0], Wn[1], Wn[2], Wn[3], Wn[4], Wn[5]
        Psi = _stack_Psi()
    controller_step(q, qd, ref[0], ref[1], ref[2], x_new[:n], x_new[n:n + p], x_new[n + p:],
                    S.geom, L, e, ed, r, qr_d, qr_dd, a, Psi, tau, dx_new[:n],
                    dx_new[n:n + p], dx_new[n + p:])
    tl = S.torque_limit
    if tl.shape[0] == n:
        for i in range(n):
            tau[i] = min(max(tau[i], -tl[i]), tl[i])
    if not (all_finite(tau) and all_finite(dx_new)):
        return 2
    for k in range(s):
        x[k] = x_new[k]
        dx[k] = dx_new[k]
    return 0
