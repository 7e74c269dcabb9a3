r"""The plant's equation of motion, Eq. (4), and its integration over a sample: written once.

Eq. (4) with the joint friction and rotor inertia of :mod:`adaptarm.models.friction`,

.. math:: (D(q) + \mathrm{diag}\,I_a)\,\ddot q
          = u - C(q, \dot q)\,\dot q - G(q) - (F_v \dot q + F_c \sigma(\dot q)),
          \qquad u = A(t)\,\mathrm{sat}(\tau) + d(t),

is assembled and solved here, and nowhere else: the compiled loop
(:mod:`adaptarm.simulation.compiled._loop`, whose ``plant_derivative`` forms D and
h = C q' + G with the model's kernels and hands them to :func:`joint_acceleration`), the
compiled plant of a URDF robot (:func:`urdf_acceleration`, over the Featherstone recursions of
:mod:`adaptarm.models.urdf_kernels`) and :class:`~adaptarm.plants.analytic.AnalyticPlant`
(:func:`acceleration`, over the model's NumPy D and bias) all end in the same right-hand side
and the same symmetric positive definite solve (:func:`spd_solve`). The friction torques and
the armature are the kernels of :mod:`adaptarm.models.friction`.

The plant is integrated over one sample with the torque held (zero-order hold) by
:func:`zoh_rk4`: ONE source of the RK4 steps, which the compiled loop compiles with its own
stage acceleration and the Python sampled loop
(:func:`adaptarm.simulation.sampled.rk4_hold`) runs as plain Python with the plant's
``acceleration``, so that the two engines step the plant with the same arithmetic.

Every kernel is plain Python over NumPy arrays that Numba compiles unchanged (indexing and
arithmetic only, outputs written into preallocated arrays, nothing allocated).
"""

from __future__ import annotations

import numba
import numpy as np

from ..models.friction import add_armature_jit, friction_torque_jit
from ..models.urdf_kernels import mass_and_bias as urdf_mass_and_bias

#: leaf kernels are inlined into the compiled loop (no call overhead there)
_jit = numba.njit(cache=True, inline="always")


def spd_solve(D, b, L, out):
    """Solve D out = b for symmetric positive definite D by an LDL^T factorisation, into ``out``.

    ``L`` (n, n) is workspace: its strict lower triangle receives the unit factor, its strict
    upper triangle the same entries times their pivot, its diagonal the reciprocals of the
    pivots (one division per pivot). ``L`` may be D itself (each entry of D is read before the
    factor overwrites it), and ``b`` may be ``out``. Written out (rather than
    ``numpy.linalg.solve``) because the compiled plant solves Eq. (4) four times per RK4 step
    and must neither allocate nor pay LAPACK's call overhead for n = 2..7; n = 2 (the paper's
    arm) uses the closed form. Returns False when D is not positive definite.
    """
    n = D.shape[0]
    if n == 2:
        # closed form (Cramer's rule): one division instead of the factorisation's chain
        a = D[0, 0]
        det = a * D[1, 1] - D[0, 1] * D[1, 0]
        if not (a > 0.0 and det > 0.0):
            return False
        inv = 1.0 / det
        b0 = b[0]
        b1 = b[1]
        out[0] = (D[1, 1] * b0 - D[0, 1] * b1) * inv
        out[1] = (a * b1 - D[1, 0] * b0) * inv
        return True
    for j in range(n):
        d = D[j, j]
        for k in range(j):
            d -= L[j, k] * L[k, j]
        if not d > 0.0:
            return False
        inv = 1.0 / d
        L[j, j] = inv
        for i in range(j + 1, n):
            s = D[i, j]
            for k in range(j):
                s -= L[i, k] * L[k, j]
            L[j, i] = s  # d_j L_ij, kept in the upper triangle: no division in the updates
            L[i, j] = s * inv
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s
    for i in range(n):
        out[i] *= L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s
    return True


spd_solve_jit = _jit(spd_solve)


def joint_acceleration(
    qd, u, D, h, friction_on, fric_P, fric_cols, coulomb_smoothing, L, f, rhs, out
):
    """q'' of Eq. (4) into ``out`` (n,): (D + diag I_a) q'' = u - (h + F_v q' + F_c sigma(q')).

    Parameters
    ----------
    qd : ndarray, shape (n,)
        Joint velocities q'.
    u : ndarray, shape (n,)
        The joint torque the actuators produce, A(t) sat(tau) + d(t).
    D : ndarray, shape (n, n)
        D(q); with ``friction_on`` the armature is added to its diagonal in place.
    h : ndarray, shape (n,)
        C(q, q') q' + G(q) (with a friction model's own friction torques, where D, h come from
        its kernels).
    friction_on : bool
        Whether the plant brings friction and armature of its own: I_a, F_v, F_c read from
        ``fric_P`` at ``fric_cols`` (:func:`adaptarm.models.friction.friction_torque`,
        ``add_armature``) with the Coulomb smoothing ``coulomb_smoothing``.
    L : ndarray, shape (n, n)
        Workspace of :func:`spd_solve` (may be D).
    f, rhs : ndarray, shape (n,)
        Workspace (``f`` may be ``out``).
    out : ndarray, shape (n,), output

    Returns
    -------
    bool
        False if D + diag I_a is not positive definite.
    """
    n = qd.shape[0]
    if friction_on:
        add_armature_jit(fric_P, fric_cols, D)
        friction_torque_jit(qd, fric_P, coulomb_smoothing, fric_cols, f)
        for i in range(n):
            rhs[i] = u[i] - (h[i] + f[i])
    else:
        for i in range(n):
            rhs[i] = u[i] - h[i]
    return spd_solve_jit(D, rhs, L, out)


joint_acceleration_jit = _jit(joint_acceleration)


def urdf_acceleration(q, qd, u, friction_on, fric_P, fric_cols, coulomb_smoothing, arrays, out):
    """q'' of Eq. (4) of a URDF robot into ``out`` (n,): D(q) by the composite-rigid-body
    algorithm and C q' + G by recursive Newton-Euler (:func:`adaptarm.models.urdf_kernels.
    mass_and_bias`), then :func:`joint_acceleration`; what
    :class:`~adaptarm.plants.pinocchio.PinocchioPlant` computes with ABA.

    ``u`` is the actuators' joint torque, the friction and armature as in
    :func:`joint_acceleration` (``PinocchioPlant.arrays()`` packs them as
    [I_a,i, F_v,i, F_c,i] at columns 3i..3i+2). ``arrays`` the robot's
    :class:`~adaptarm.models.urdf_kernels.KernelArrays` (its work arrays are used: not
    thread-safe on one ``arrays``). Returns False if D + diag I_a is not positive definite.
    """
    M, h, w = arrays.M, arrays.h, arrays.u
    urdf_mass_and_bias(q, qd, arrays, M, h)
    return joint_acceleration_jit(
        qd, u, M, h, friction_on, fric_P, fric_cols, coulomb_smoothing, M, out, w, out
    )


urdf_acceleration_jit = numba.njit(cache=True)(urdf_acceleration)


def acceleration(D, h, u):
    """q'' of Eq. (4) from NumPy arrays, D(q) q'' = u - h: a plant's D(q) (with its armature),
    its bias h (C q' + G and its friction torques) and the joint torque u, by
    :func:`joint_acceleration` (the plant brings no friction beside h).

    Raises
    ------
    numpy.linalg.LinAlgError
        If D is not positive definite (the simulation loops report it as a diverged run).
    """
    M = np.array(D, dtype=float, order="C")  # a copy: the factor is written into it
    n = M.shape[0]
    out = np.empty(n)
    if not joint_acceleration_jit(
        out,
        np.ascontiguousarray(u, dtype=float),
        M,
        np.ascontiguousarray(h, dtype=float),
        False,
        _NO_P,
        _NO_COLS,
        1.0,
        M,
        out,
        np.empty(n),
        out,
    ):
        if not np.all(np.isfinite(D)):  # a diverged state: q'' is not a number either
            out[:] = np.nan
            return out
        raise np.linalg.LinAlgError("the plant's mass matrix D(q) is not positive definite")
    return out


#: the friction arguments of :func:`acceleration`, unused (no friction beside h)
_NO_P = np.zeros(0)
_NO_COLS = np.zeros((0, 3), dtype=np.int64)


def zoh_rk4(stage_acceleration):
    """The plant's RK4 steps with the torque held, over the stage acceleration
    ``stage_acceleration``: returns ``rk4_hold(q, qd, tau, a, b, substeps, S, a1, a2, a3, a4,
    qs, vs)``.

    ``rk4_hold`` takes ``substeps`` classical RK4 steps of (q, q') from a to b with tau held,
    in place on q and qd (n,); a1..a4 receive the stage accelerations, qs, vs the stage
    states (workspace, n each). Each stage calls
    ``stage_acceleration(t, stage, q, qd, tau, S, out)`` (stage 0..3; stages 1 and 2 share
    t + dt/2, so stage 2 may reuse the actuator torque of stage 1), which writes
    q'' into ``out`` and returns False where D is not positive definite; ``S`` is what it
    needs (the compiled loop: its plant arrays and workspace; the Python loop: the plant).
    ``rk4_hold`` returns True when every stage did.

    The same source serves both sampled engines: the compiled loop compiles (and inlines) it
    with its compiled stage, the Python loop runs it as plain Python with one that calls
    ``plant.acceleration``, so the two step the plant with the same arithmetic.
    """

    def rk4_hold(q, qd, tau, a, b, substeps, S, a1, a2, a3, a4, qs, vs):
        n = q.shape[0]
        dt = (b - a) / substeps
        half = 0.5 * dt
        ok = True
        for s in range(substeps):
            t = a + s * dt
            # the four stages through one call site of the stage acceleration (compiled:
            # inlined once, not four times); stage velocities are the stage states' qd:
            # k1 = qd, k2 = qd + dt/2 a1, k3 = qd + dt/2 a2, k4 = qd + dt a3
            for stage in range(4):
                if stage == 0:
                    ts = t
                    qq, vv, out = q, qd, a1
                else:
                    c = dt if stage == 3 else half
                    ts = t + c
                    prev = a1 if stage == 1 else (a2 if stage == 2 else a3)
                    for i in range(n):
                        qs[i] = q[i] + c * (qd[i] if stage == 1 else vs[i])
                        vs[i] = qd[i] + c * prev[i]
                    qq, vv = qs, vs
                    out = a2 if stage == 1 else (a3 if stage == 2 else a4)
                ok &= stage_acceleration(ts, stage, qq, vv, tau, S, out)
            for i in range(n):
                v1 = qd[i]
                v2 = qd[i] + 0.5 * dt * a1[i]
                v3 = qd[i] + 0.5 * dt * a2[i]
                v4 = qd[i] + dt * a3[i]
                q[i] = q[i] + (dt / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
                qd[i] = qd[i] + (dt / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
        return ok

    return rk4_hold


__all__ = [
    "spd_solve",
    "joint_acceleration",
    "urdf_acceleration",
    "acceleration",
    "zoh_rk4",
]
