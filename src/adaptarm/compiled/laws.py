"""The controller's equations as scalar kernels, written once for every engine.

Each function here is plain Python over NumPy arrays that Numba compiles unchanged (indexing and
arithmetic only, every output written into a preallocated array, nothing allocated). The Python
:class:`~adaptarm.control.adaptive.AdaptiveController` calls the compiled versions
(:data:`filter_signals_jit`, :data:`adaptive_law_jit`), and the compiled closed loops of
:mod:`adaptarm.compiled` call the very same ones, so the two paths cannot drift apart.

Filter state-space form (see :mod:`adaptarm.control.filters`): H_i^-1(s) = s + c_i + R_i(s),
R realised by (A_f, B_f, C_f) of total order m (m = 0 for H(s) = 1/(s + lambda)).
"""

from __future__ import annotations

import math

import numba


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


#: ``gamma_mode`` values of :func:`adaptive_law`
GAMMA_FROZEN, GAMMA_DIAGONAL, GAMMA_FULL = 0, 1, 2


def adaptive_law(Psi, r, z, P_hat, A_hat_inv, K, Ki, gamma_mode, Gamma, tau, dz, dP_hat):
    r"""Output and adaptation of the paper's controller, Eqs. (17), (18) and (23).

    tau = A_hat^-1 [Psi P_hat + K r + Ki z] (17)-(18), z' = r, P_hat' = Gamma Psi^T r (23).

    Parameters
    ----------
    Psi : ndarray, shape (n, p)
        Row-decoupled regressor Psi(q, q', q_r', q_r'') of Eqs. (5)-(7).
    r, z : ndarray, shape (n,)
        Composite error (Eq. 2) and its integral.
    P_hat : ndarray, shape (p,)
    A_hat_inv : ndarray, shape (n,)
        Diagonal of A_hat^-1.
    K, Ki : ndarray, shape (n, n)
    gamma_mode : int
        0: adaptation off (P_hat' = 0, Sec. 4.2); 1: diagonal Gamma (only its diagonal is read);
        2: full Gamma.
    Gamma : ndarray, shape (p, p)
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
    if gamma_mode == GAMMA_FULL:
        for j in range(p):
            dP_hat[j] = 0.0
        for k in range(p):
            acc = 0.0
            for i in range(n):
                acc += Psi[i, k] * r[i]
            for j in range(p):
                dP_hat[j] += Gamma[j, k] * acc
    elif gamma_mode == GAMMA_DIAGONAL:
        for j in range(p):
            acc = 0.0
            for i in range(n):
                acc += Psi[i, j] * r[i]
            dP_hat[j] = Gamma[j, j] * acc
    else:
        for j in range(p):
            dP_hat[j] = 0.0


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
# the mid-level functions of the loop stay separate so that compilation stays short
filter_signals_jit = numba.njit(cache=True, inline="always")(filter_signals)
adaptive_law_jit = numba.njit(cache=True, inline="always")(adaptive_law)
spd_solve_jit = numba.njit(cache=True, inline="always")(spd_solve)
