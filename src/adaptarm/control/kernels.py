r"""The controller's equations as scalar kernels: each written once, and every engine calls them.

Each function here is plain Python over NumPy arrays that Numba compiles unchanged (indexing and
arithmetic only, every output written into a preallocated array, nothing allocated). The NumPy
controllers (:class:`~adaptarm.control.adaptive.AdaptiveController`,
:class:`~adaptarm.control.computed_torque.ComputedTorqueController`, the robust modifications
and :class:`~adaptarm.control.filters.ErrorFilter`) call the compiled versions (``*_jit``), and
the compiled closed loop, the batch runner and the real-time step call the very same ones, so
no engine can drift from another.

A law hands its numbers to the kernels as one :data:`LawArrays` (``law.arrays()``): integer
codes select the law, the adaptation gain's form, the robust modification and the anti-windup;
every array has a fixed shape whatever the options (unused entries are zero or inf), so that
runs with different options stack into one batch.

========================  ===========================================================
kernel                    equation
========================  ===========================================================
:func:`filter_signals`    e, e', r, q_r', q_r'' and x_f' of Eqs. (1)-(3)
:func:`adaptive_law`      tau of Eqs. (17)-(18), z' = r (with conditional anti-windup),
                          P_hat' of Eq. (23) with sigma, e-mod, dead zone, box projection
:func:`ct_acceleration`   a = q_d'' + K_v e' + K_p e, the reference of Eq. (14)
:func:`computed_torque`   tau of Eq. (14) from Psi(q, q', q', a) P
:func:`euler_update`      x_{k+1} = x_k + h x' (the sampled and real-time update)
:func:`post_update`       clip of P_hat to the projection box after an update
:func:`all_finite`        the guard: every entry finite
:func:`lyapunov_value`    V of Eq. (A1)
:func:`spd_solve`         D x = b for the plant's Eq. (4)
========================  ===========================================================

Filter state-space form (see :mod:`adaptarm.control.filters`): H_i^-1(s) = s + c_i + R_i(s),
R realised by (A_f, B_f, C_f) of total order m (m = 0 for H(s) = 1/(s + lambda)).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba

#: ``LawArrays.law``: the paper's law (Eqs. 17, 18, 23; adaptation off with GAMMA_FROZEN) or
#: computed torque (Eq. 14)
LAW_ADAPTIVE, LAW_COMPUTED_TORQUE = 0, 1
#: ``LawArrays.gamma_mode``: how Eq. (23) reads Gamma
GAMMA_FROZEN, GAMMA_DIAGONAL, GAMMA_FULL = 0, 1, 2
#: ``LawArrays.robust``: the modification of Eq. (23) (:mod:`adaptarm.control.robust`)
ROBUST_NONE, ROBUST_SIGMA, ROBUST_EMOD, ROBUST_PROJECTION, ROBUST_DEADZONE = 0, 1, 2, 3, 4
#: ``LawArrays.windup``: integral action z' = r, or conditional integration
WINDUP_NONE, WINDUP_CONDITIONAL = 0, 1

#: Everything a law's kernels read, n joints, p parameters, m filter states:
#:
#: - ``law``, ``gamma_mode``, ``robust``, ``windup``: int codes (above);
#: - ``A_hat_inv`` (n,): diagonal of A_hat^-1; ``K``, ``Ki``, ``Kp``, ``Kv`` (n, n);
#: - ``Gamma`` (p, p); ``P_hat0`` (p,): the leakage's prior;
#: - ``robust_gain``: sigma (1/s) or nu (s/rad); ``lower``, ``upper`` (p,): the box, ``eps``
#:   (p,) its boundary layer; ``width`` (n,): the dead zone;
#: - ``torque_limit`` (n,): the limit anti-windup acts on (inf: none);
#: - ``c`` (n,), ``A_f`` (m, m), ``B_f`` (m, n), ``C_f`` (n, m): H(s) of Eq. (2).
LawArrays = namedtuple("LawArrays", (
    "law", "A_hat_inv", "K", "Ki", "Kp", "Kv", "gamma_mode", "Gamma", "robust", "robust_gain",
    "P_hat0", "lower", "upper", "eps", "width", "windup", "torque_limit", "c", "A_f", "B_f", "C_f",
))


def filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, dx_f):
    r"""Error signals of Eqs. (1)-(3) and the filter state derivative.

    e = q_d - q (1); r = e' + c e + C_f x_f (2); q_r' = q_d' + c e + C_f x_f and
    q_r'' = q_d'' + c e' + C_f x_f' (3), with x_f' = A_f x_f + B_f e. For the usual
    H(s) = 1/(s + lambda): r = e' + lambda e, q_r' = q_d' + lambda e, q_r'' = q_d'' + lambda e'.

    Parameters
    ----------
    q, qd, q_d, qd_d, qdd_d : ndarray, shape (n,)
        Measurement and reference at one instant.
    x_f : ndarray, shape (m,)
        Filter state.
    c : ndarray, shape (n,)
    A_f, B_f, C_f : ndarray, shapes (m, m), (m, n), (n, m)
    e, ed, r, qr_d, qr_dd : ndarray, shape (n,), outputs
        e, e', r, q_r', q_r''.
    dx_f : ndarray, shape (m,), output
        x_f'.
    """
    n = q.shape[0]
    m = x_f.shape[0]
    for i in range(n):
        ei = q_d[i] - q[i]
        edi = qd_d[i] - qd[i]
        e[i] = ei
        ed[i] = edi
        r[i] = edi + c[i] * ei
        qr_d[i] = qd_d[i] + c[i] * ei
        qr_dd[i] = qdd_d[i] + c[i] * edi
    for k in range(m):
        acc = 0.0
        for j in range(m):
            acc += A_f[k, j] * x_f[j]
        for i in range(n):
            acc += B_f[k, i] * e[i]
        dx_f[k] = acc
    for i in range(n):
        for k in range(m):
            r[i] += C_f[i, k] * x_f[k]
            qr_d[i] += C_f[i, k] * x_f[k]
            qr_dd[i] += C_f[i, k] * dx_f[k]


def dead_zone_error(r, width, out):
    """r_a = r - w sat(r / w): zero while |r_i| <= w_i (the dead zone of Eq. 23's error)."""
    for i in range(r.shape[0]):
        out[i] = r[i] - min(max(r[i], -width[i]), width[i])


def project_rate(P_hat, rate, lower, upper, eps):
    """Smooth box projection of the rate P_hat' in place (Pomet & Praly 1992): the outward
    component is scaled linearly to zero over the boundary layer ``eps`` inside the box."""
    for j in range(rate.shape[0]):
        v = rate[j]
        if v > 0.0 and P_hat[j] > upper[j] - eps[j]:
            rate[j] = v * min(max((upper[j] - P_hat[j]) / eps[j], 0.0), 1.0)
        elif v < 0.0 and P_hat[j] < lower[j] + eps[j]:
            rate[j] = v * min(max((P_hat[j] - lower[j]) / eps[j], 0.0), 1.0)


def clip_box(P_hat, lower, upper):
    """P_hat clipped to lower <= P_hat <= upper, in place (after a sampled update)."""
    for j in range(P_hat.shape[0]):
        P_hat[j] = min(max(P_hat[j], lower[j]), upper[j])


def adaptive_law(Psi, r, z, P_hat, A_hat_inv, K, Ki, gamma_mode, Gamma, robust, robust_gain,
                 P_hat0, lower, upper, eps, width, windup, torque_limit, tau, dz, dP_hat):
    r"""Output and state derivative of the paper's controller, Eqs. (17), (18) and (23).

    tau = A_hat^-1 [Psi P_hat + K r + Ki z] (17)-(18); z' = r, or with conditional
    anti-windup z_i' = 0 while |tau_i| > limit_i and r_i (Ki)_ii tau_i > 0;

    P_hat' = Proj(Gamma [Psi^T r_a - l]) (23), with r_a = r, or r through the dead zone;
    the leakage l = sigma (P_hat - P_hat0) (sigma-modification), nu |r| (P_hat - P_hat0)
    (e-modification) or 0; Proj the smooth box projection or the identity. Adaptation off
    (``gamma_mode`` GAMMA_FROZEN) gives P_hat' = 0 (Sec. 4.2).

    Parameters
    ----------
    Psi : ndarray, shape (n, p)
        Row-decoupled regressor Psi(q, q', q_r', q_r'') of Eqs. (5)-(7).
    r, z : ndarray, shape (n,)
        Composite error (Eq. 2) and its integral.
    P_hat : ndarray, shape (p,)
    A_hat_inv, K, Ki, gamma_mode, Gamma, robust, robust_gain, P_hat0, lower, upper, eps, width,
    windup, torque_limit
        The fields of the law's :data:`LawArrays` (:func:`adaptive_args`), passed one by one:
        the compiled loop unpacks them once per run (a namedtuple read inside the sample loop
        would cost reference counting on every step).
    tau, dz, dP_hat : ndarray, outputs, shapes (n,), (n,), (p,)
    """
    n = Psi.shape[0]
    p = Psi.shape[1]
    for i in range(n):
        s_psi = 0.0
        for j in range(p):
            s_psi += Psi[i, j] * P_hat[j]
        s_k = 0.0
        s_ki = 0.0
        for j in range(n):
            s_k += K[i, j] * r[j]
            s_ki += Ki[i, j] * z[j]
        tau[i] = A_hat_inv[i] * (s_psi + s_k + s_ki)
        dz[i] = r[i]
    if windup == WINDUP_CONDITIONAL:
        for i in range(n):
            if abs(tau[i]) > torque_limit[i] and r[i] * Ki[i, i] * tau[i] > 0.0:
                dz[i] = 0.0
    mode = gamma_mode
    if mode == GAMMA_FROZEN:
        for j in range(p):
            dP_hat[j] = 0.0
        return
    kind = robust
    # leakage coefficient s of l = s (P_hat - P_hat0)
    s = 0.0
    if kind == ROBUST_SIGMA:
        s = robust_gain
    elif kind == ROBUST_EMOD:
        rr = 0.0
        for i in range(n):
            rr += r[i] * r[i]
        s = robust_gain * math.sqrt(rr)
    leak = kind == ROBUST_SIGMA or kind == ROBUST_EMOD
    if mode == GAMMA_FULL:
        for j in range(p):
            dP_hat[j] = 0.0
    for k in range(p):
        g = 0.0
        for i in range(n):
            ri = r[i]
            if kind == ROBUST_DEADZONE:
                ri = ri - min(max(ri, -width[i]), width[i])
            g += Psi[i, k] * ri
        if leak:
            g = g - s * (P_hat[k] - P_hat0[k])
        if mode == GAMMA_FULL:
            for j in range(p):
                dP_hat[j] += Gamma[j, k] * g
        else:
            dP_hat[k] = Gamma[k, k] * g
    if kind == ROBUST_PROJECTION:
        project_rate_jit(P_hat, dP_hat, lower, upper, eps)


def ct_acceleration(qdd_d, e, ed, Kp, Kv, a):
    """a = q_d'' + K_v e' + K_p e, the acceleration computed torque asks for (Eq. 14)."""
    n = e.shape[0]
    for i in range(n):
        s_v = 0.0
        s_p = 0.0
        for j in range(n):
            s_v += Kv[i, j] * ed[j]
            s_p += Kp[i, j] * e[j]
        a[i] = qdd_d[i] + s_v + s_p


def computed_torque(Psi, r, P_hat, A_hat_inv, tau, dz, dP_hat):
    r"""Computed torque with A_hat, Eq. (14), and its (reporting) state derivative.

    tau = A_hat^-1 Psi(q, q', q', a) P = A_hat^-1 [D(q) a + C(q, q') q' + G(q)] with
    a = q_d'' + K_v e' + K_p e (:func:`ct_acceleration`) and P the law's model parameters (held in
    the P_hat slot of the state); z' = r (reported, unused by the law), P' = 0.
    """
    n = Psi.shape[0]
    p = Psi.shape[1]
    for i in range(n):
        acc = 0.0
        for j in range(p):
            acc += Psi[i, j] * P_hat[j]
        tau[i] = A_hat_inv[i] * acc
        dz[i] = r[i]
    for j in range(p):
        dP_hat[j] = 0.0


def euler_update(x, dx, h, out):
    """out = x + h dx (forward Euler; ``out`` may be ``x``)."""
    for k in range(x.shape[0]):
        out[k] = x[k] + h * dx[k]


def post_update(P_hat, robust, lower, upper):
    """After a discrete-time update: clip P_hat to the projection box (if the law has one:
    ``robust`` is the law's robust code)."""
    if robust == ROBUST_PROJECTION:
        clip_box_jit(P_hat, lower, upper)


def all_finite(a):
    """True when every entry of the 1-d array ``a`` is finite (the guard of every update)."""
    for k in range(a.shape[0]):
        if not math.isfinite(a[k]):
            return False
    return True


def lyapunov_value(D, r, z, P_hat, P, LKi, ML, Q_inv, eta):
    r"""V of Eq. (A1): 1/2 (r^T D r + z^T A A_hat^-1 Ki z + eta^T Q^-1 eta), eta = P - M P_hat.

    ``D`` is D(q) of the true model; ``LKi`` = A A_hat^-1 Ki, ``ML`` the diagonal of
    M(A A_hat^-1), ``Q_inv`` = (M(A A_hat^-1) Gamma)^-1 (the law's ``lyapunov_weights``);
    ``eta`` (p,) is workspace.
    """
    n = r.shape[0]
    p = P.shape[0]
    v = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += D[i, j] * r[j]
        v += r[i] * acc
    w = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += LKi[i, j] * z[j]
        w += z[i] * acc
    for j in range(p):
        eta[j] = P[j] - ML[j] * P_hat[j]
    u = 0.0
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += Q_inv[i, j] * eta[j]
        u += eta[i] * acc
    return 0.5 * (v + w + u)


def spd_solve(D, b, L, out):
    """Solve D out = b for symmetric positive definite D by an LDL^T factorisation, into ``out``.

    ``L`` (n, n) is workspace: its strict lower triangle receives the unit factor, its strict
    upper triangle the same entries times their pivot, its diagonal the reciprocals of the
    pivots (one division per pivot). Written out (rather than ``numpy.linalg.solve``) because the
    compiled plant solves Eq. (4) four times per RK4 step and must neither allocate nor pay
    LAPACK's call overhead for n = 2..7; n = 2 (the paper's arm) uses the closed form. Returns
    False when D is not positive definite.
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


# inline="always" (leaf kernels only): the compiled loop pays no call overhead for them, while
# its mid-level functions stay separate so that compilation stays short
_jit = numba.njit(cache=True, inline="always")
filter_signals_jit = _jit(filter_signals)
dead_zone_error_jit = _jit(dead_zone_error)
project_rate_jit = _jit(project_rate)
clip_box_jit = _jit(clip_box)
adaptive_law_jit = _jit(adaptive_law)
ct_acceleration_jit = _jit(ct_acceleration)
computed_torque_jit = _jit(computed_torque)
euler_update_jit = _jit(euler_update)
post_update_jit = _jit(post_update)
all_finite_jit = _jit(all_finite)
lyapunov_value_jit = _jit(lyapunov_value)
spd_solve_jit = _jit(spd_solve)


@numba.njit(cache=True)
def law_at(S, r):  # pragma: no cover - compiled
    """Run ``r`` of a stacked :data:`LawArrays` (every field with a leading run axis)."""
    return LawArrays(
        S.law[r], S.A_hat_inv[r], S.K[r], S.Ki[r], S.Kp[r], S.Kv[r], S.gamma_mode[r], S.Gamma[r],
        S.robust[r], S.robust_gain[r], S.P_hat0[r], S.lower[r], S.upper[r], S.eps[r],
        S.width[r], S.windup[r], S.torque_limit[r], S.c[r], S.A_f[r], S.B_f[r], S.C_f[r],
    )


def stack_laws(laws) -> LawArrays:
    """Many runs' :data:`LawArrays` (same shapes) as one, each field with a leading run axis."""
    import numpy as np

    out = {}
    for name in LawArrays._fields:
        vals = [getattr(a, name) for a in laws]
        if isinstance(vals[0], int):
            out[name] = np.array(vals, dtype=np.int64)
        elif isinstance(vals[0], float):
            out[name] = np.array(vals, dtype=float)
        else:
            out[name] = np.ascontiguousarray(np.stack(vals), dtype=float)
    return LawArrays(**out)


def flatten_law(L: LawArrays):
    """A :data:`LawArrays` as one int64 array of its codes and one float64 buffer of its numbers
    (``robust_gain``, then every array field in order, flattened): two arguments instead of a
    namedtuple, whose boxing costs microseconds per call from Python (the real-time step)."""
    import numpy as np

    ints = np.array([L.law, L.gamma_mode, L.robust, L.windup], dtype=np.int64)
    parts = [np.array([L.robust_gain], float)]
    parts += [np.ravel(getattr(L, f)) for f in _ARRAY_FIELDS]
    return ints, np.ascontiguousarray(np.concatenate(parts), dtype=float)


_ARRAY_FIELDS = ("A_hat_inv", "K", "Ki", "Kp", "Kv", "Gamma", "P_hat0", "lower", "upper", "eps",
                 "width", "torque_limit", "c", "A_f", "B_f", "C_f")


@numba.njit(cache=True, inline="always")
def unflatten_law(ints, F, n, p, m):  # pragma: no cover - compiled
    """The :data:`LawArrays` of :func:`flatten_law` for n joints, p parameters and m filter
    states, as views of ``F`` (nothing copied)."""
    o = 1
    A_hat_inv = F[o:o + n]
    o += n
    K = F[o:o + n * n].reshape((n, n))
    o += n * n
    Ki = F[o:o + n * n].reshape((n, n))
    o += n * n
    Kp = F[o:o + n * n].reshape((n, n))
    o += n * n
    Kv = F[o:o + n * n].reshape((n, n))
    o += n * n
    Gamma = F[o:o + p * p].reshape((p, p))
    o += p * p
    P_hat0 = F[o:o + p]
    o += p
    lower = F[o:o + p]
    o += p
    upper = F[o:o + p]
    o += p
    eps = F[o:o + p]
    o += p
    width = F[o:o + n]
    o += n
    torque_limit = F[o:o + n]
    o += n
    c = F[o:o + n]
    o += n
    A_f = F[o:o + m * m].reshape((m, m))
    o += m * m
    B_f = F[o:o + m * n].reshape((m, n))
    o += m * n
    C_f = F[o:o + n * m].reshape((n, m))
    return LawArrays(ints[0], A_hat_inv, K, Ki, Kp, Kv, ints[1], Gamma, ints[2], F[0], P_hat0,
                     lower, upper, eps, width, ints[3], torque_limit, c, A_f, B_f, C_f)


@numba.njit(cache=True)
def adaptive_law_flat(Psi, r, z, P_hat, ints, F, m, tau, dz, dP_hat):  # pragma: no cover
    """:func:`adaptive_law` with the law flattened (:func:`flatten_law`; the NumPy path)."""
    L = unflatten_law(ints, F, Psi.shape[0], Psi.shape[1], m)
    adaptive_law_jit(Psi, r, z, P_hat, L.A_hat_inv, L.K, L.Ki, L.gamma_mode, L.Gamma, L.robust,
                     L.robust_gain, L.P_hat0, L.lower, L.upper, L.eps, L.width, L.windup,
                     L.torque_limit, tau, dz, dP_hat)


@numba.njit(cache=True)
def computed_torque_flat(Psi, r, P_hat, ints, F, m, tau, dz, dP_hat):  # pragma: no cover
    """:func:`computed_torque` with the law flattened (:func:`flatten_law`)."""
    L = unflatten_law(ints, F, Psi.shape[0], Psi.shape[1], m)
    computed_torque_jit(Psi, r, P_hat, L.A_hat_inv, tau, dz, dP_hat)


def adaptive_args(L: LawArrays) -> tuple:
    """The gain arguments of :func:`adaptive_law` from a :data:`LawArrays`, in order."""
    return (L.A_hat_inv, L.K, L.Ki, L.gamma_mode, L.Gamma, L.robust, L.robust_gain, L.P_hat0,
            L.lower, L.upper, L.eps, L.width, L.windup, L.torque_limit)
