"""The compiled sampled-data closed loop, generic over one model's kernel set.

This module is written once, as a template bound to the two-link kernels (the import marked
``KERNELS`` below). :func:`adaptarm.compiled.engine.loop_module` binds it to a model's kernels
by writing a copy of this source, with only that line changed, into the cache folder under a
name that hashes every source file the loop depends on, and importing it: each kernel set and
each version of the equations gets its own on-disk Numba cache (a second process pays no
compilation, and an edited kernel is never served from a stale cache). Only absolute imports
may appear here.

Semantics are those of :func:`adaptarm.simulation.sampled.simulate_sampled`: at each sample
t_k = k h the controller evaluates tau_k and its state derivative f, updates its state by
x_{k+1} = x_k + h f (forward Euler), and the plant of Eq. (4) is integrated over [t_k, t_{k+1}]
by ``substeps`` classical RK4 steps with tau_k held (split at plant breakpoints).
"""

import math

import numpy as np
from numba import njit, prange

from adaptarm.compiled.laws import adaptive_law_jit as adaptive_law
from adaptarm.compiled.laws import filter_signals_jit as filter_signals
from adaptarm.compiled.laws import spd_solve_jit as spd_solve
from adaptarm.compiled.kernels_two_link import coriolis_matrix, gravity, mass_matrix, regressor  # KERNELS

#: Numba's disk cache keys a function on its own file only, not on the files of the kernels it
#: inlines, so only the generated copies (whose file names hash every source they depend on,
#: see adaptarm.compiled.engine.loop_module) are cached; this template itself never is.
_CACHE = __name__ != "adaptarm.compiled._loop"

#: status codes of :func:`simulate_run`
OK, NONFINITE, NOT_DEFINITE = 0, 1, 2
#: layout of a row of run metrics, n = dof: sum e^2 (n), max |e| (n), |e(T)| (n), max |tau| (n),
#: V(0), V(T), largest rise of V between output points
N_EXTRA_METRICS = 3


@njit(cache=_CACHE, inline="always")
def adaptive_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, A_hat_inv, K, Ki, gamma_mode, Gamma,
                  c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, Psi, tau, dz, dP_hat, dx_f):
    """One controller step: signals (Eqs. 1-3), regressor Psi (5-7), tau (17-18), x' (23).

    Inputs: measurement q, qd; reference q_d, qd_d, qdd_d; controller state z (n), P_hat (p),
    x_f (m); the gains (see :func:`adaptarm.compiled.engine.controller_arrays`). Outputs, all
    preallocated: e, ed, r, qr_d, qr_dd (n), Psi (n, p), tau (n) and the state derivative
    dz, dP_hat, dx_f. Allocates nothing and takes no array slices (each slice would cost an
    atomic reference count): suitable for a real-time loop.
    """
    filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, dx_f)
    regressor(q, qd, qr_d, qr_dd, geom, Psi)
    adaptive_law(Psi, r, z, P_hat, A_hat_inv, K, Ki, gamma_mode, Gamma, tau, dz, dP_hat)


@njit(cache=_CACHE)
def realtime_step(q, qd, q_d, qd_d, qdd_d, dt, x, dx, x_new, dx_new, n, p, geom, A_hat_inv, K, Ki,
                  gamma_mode, Gamma, c, A_f, B_f, C_f, torque_limit, e, ed, r, qr_d, qr_dd, Psi,
                  tau):
    """The guarded step of :class:`adaptarm.realtime.Controller` in one compiled call.

    Checks the measurement, advances the state over the time since the last step by forward
    Euler (x_new = x + dt dx; dt < 0 on the first step: x_new = x), runs :func:`adaptive_step`
    on x_new into dx_new and tau, clips tau to ``torque_limit`` (an empty array: no limit).
    Returns 0 on success, 1 for a non-finite measurement, 2 for a non-finite torque or state
    derivative; the caller commits x_new, dx_new only on 0.
    """
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i])):
            return 1
    m = x.shape[0]
    if dt >= 0.0:
        for k in range(m):
            x_new[k] = x[k] + dt * dx[k]
    else:
        for k in range(m):
            x_new[k] = x[k]
    adaptive_step(q, qd, q_d, qd_d, qdd_d, x_new[:n], x_new[n:n + p], x_new[n + p:], geom,
                  A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd,
                  Psi, tau, dx_new[:n], dx_new[n:n + p], dx_new[n + p:])
    if torque_limit.shape[0] == n:
        for i in range(n):
            tau[i] = min(max(tau[i], -torque_limit[i]), torque_limit[i])
    for i in range(n):
        if not math.isfinite(tau[i]):
            return 2
    for k in range(m):
        if not math.isfinite(dx_new[k]):
            return 2
    return 0


@njit(cache=_CACHE)
def plant_derivative(q, qd, tau, P, geom, A, D, Cm, G, L, rhs, qdd):
    """q'' = D^-1 (A tau - C q' - G), Eq. (4), into ``qdd``; False if D is not positive definite."""
    n = A.shape[0]
    mass_matrix(q, P, geom, D)
    coriolis_matrix(q, qd, P, geom, Cm)
    gravity(q, P, geom, G)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += Cm[i, j] * qd[j]
        rhs[i] = A[i] * tau[i] - (acc + G[i])
    return spd_solve(D, rhs, L, qdd)


@njit(cache=_CACHE)
def rk4_hold(q, qd, tau, a, b, substeps, P, geom, A, a1, a2, a3, a4, qs, vs, D, Cm, G, L, rhs):
    """``substeps`` classical RK4 steps of the plant from a to b with tau held, in place on
    (q, qd); a1..a4 (n) receive the stage accelerations, qs, vs the stage states."""
    n = q.shape[0]
    dt = (b - a) / substeps
    ok = True
    for _ in range(substeps):
        # stage velocities are the stage states' qd: k1 = qd, k2 = qd + dt/2 a1, ...
        ok &= plant_derivative(q, qd, tau, P, geom, A, D, Cm, G, L, rhs, a1)
        for i in range(n):
            qs[i] = q[i] + 0.5 * dt * qd[i]
            vs[i] = qd[i] + 0.5 * dt * a1[i]
        ok &= plant_derivative(qs, vs, tau, P, geom, A, D, Cm, G, L, rhs, a2)
        for i in range(n):
            qs[i] = q[i] + 0.5 * dt * (qd[i] + 0.5 * dt * a1[i])
            vs[i] = qd[i] + 0.5 * dt * a2[i]
        ok &= plant_derivative(qs, vs, tau, P, geom, A, D, Cm, G, L, rhs, a3)
        for i in range(n):
            qs[i] = q[i] + dt * (qd[i] + 0.5 * dt * a2[i])
            vs[i] = qd[i] + dt * a3[i]
        ok &= plant_derivative(qs, vs, tau, P, geom, A, D, Cm, G, L, rhs, a4)
        for i in range(n):
            v1 = qd[i]
            v2 = qd[i] + 0.5 * dt * a1[i]
            v3 = qd[i] + 0.5 * dt * a2[i]
            v4 = qd[i] + dt * a3[i]
            q[i] = q[i] + (dt / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
            qd[i] = qd[i] + (dt / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
    return ok


@njit(cache=_CACHE)
def lyapunov_value(q, r, z, P_hat, P, geom, LKi, ML, Q_inv, D, eta):
    """V of Eq. (A1): 1/2 (r^T D r + z^T A A_hat^-1 Ki z + eta^T Q^-1 eta), eta = P - M P_hat."""
    n = q.shape[0]
    p = P.shape[0]
    mass_matrix(q, P, geom, D)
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


@njit(cache=_CACHE)
def simulate_run(q0, qd0, x, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps, P, geom,
                 A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, want_V, LKi, ML,
                 Q_inv, store, T, Y, TAU, E, R, V, metrics):
    """One sampled-data run. ``x`` (controller state [z, P_hat, x_f]) is updated in place to
    its value at the end.

    Qd, QDd, QDDd (n_samples + 1, n): reference at the samples. With ``store`` the output grid
    (every ``every``-th sample) is written to T, Y = [q, q', x], TAU, E, R, V; ``metrics``
    (4 n + 3,) always receives the run's metrics (see ``N_EXTRA_METRICS``).

    Returns
    -------
    status : int
        OK, NONFINITE or NOT_DEFINITE.
    k : int
        Number of samples completed.
    nfev : int
        Plant right-hand-side evaluations.
    """
    n = q0.shape[0]
    p = P.shape[0]
    m = x.shape[0] - n - p
    ns = x.shape[0]
    q = q0.copy()
    qd = qd0.copy()
    z = x[:n].copy()
    P_hat = x[n:n + p].copy()
    x_f = x[n + p:].copy()
    dz = np.empty(n)
    dP_hat = np.empty(p)
    dx_f = np.empty(m)
    e = np.empty(n)
    ed = np.empty(n)
    r = np.empty(n)
    qr_d = np.empty(n)
    qr_dd = np.empty(n)
    q_d = np.empty(n)
    qd_d = np.empty(n)
    qdd_d = np.empty(n)
    Psi = np.empty((n, p))
    tau = np.empty(n)
    a1 = np.empty(n)
    a2 = np.empty(n)
    a3 = np.empty(n)
    a4 = np.empty(n)
    qs = np.empty(n)
    vs = np.empty(n)
    D = np.empty((n, n))
    Cm = np.empty((n, n))
    G = np.empty(n)
    L = np.empty((n, n))
    rhs = np.empty(n)
    eta = np.empty(p)
    for i in range(4 * n + N_EXTRA_METRICS):
        metrics[i] = 0.0
    n_out = 0
    V_prev = 0.0
    rise = 0.0
    nfev = 0
    status = OK
    k_done = 0
    for k in range(n_samples + 1):
        t_k = k * h
        for i in range(n):
            q_d[i] = Qd[k, i]
            qd_d[i] = QDd[k, i]
            qdd_d[i] = QDDd[k, i]
        adaptive_step(q, qd, q_d, qd_d, qdd_d, z, P_hat, x_f, geom, A_hat_inv, K, Ki, gamma_mode,
                      Gamma, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, Psi, tau, dz, dP_hat, dx_f)
        if k % every == 0:
            if want_V:
                v = lyapunov_value(q, r, z, P_hat, P, geom, LKi, ML, Q_inv, D, eta)
            else:
                v = np.nan
            for i in range(n):
                metrics[i] += e[i] * e[i]
                metrics[n + i] = max(metrics[n + i], abs(e[i]))
                metrics[2 * n + i] = abs(e[i])
                metrics[3 * n + i] = max(metrics[3 * n + i], abs(tau[i]))
            if n_out == 0:
                metrics[4 * n] = v
            else:
                rise = max(rise, v - V_prev)
            V_prev = v
            if store:
                T[n_out] = t_k
                for i in range(n):
                    Y[n_out, i] = q[i]
                    Y[n_out, n + i] = qd[i]
                    Y[n_out, 2 * n + i] = z[i]
                    TAU[n_out, i] = tau[i]
                    E[n_out, i] = e[i]
                    R[n_out, i] = r[i]
                for j in range(p):
                    Y[n_out, 3 * n + j] = P_hat[j]
                for j in range(m):
                    Y[n_out, 3 * n + p + j] = x_f[j]
                V[n_out] = v
            n_out += 1
        if k == n_samples:
            k_done = k
            break
        for i in range(n):
            z[i] = z[i] + h * dz[i]
        for j in range(p):
            P_hat[j] = P_hat[j] + h * dP_hat[j]
        for j in range(m):
            x_f[j] = x_f[j] + h * dx_f[j]
        a = t_k
        t_next = t_k + h
        ok = True
        for bp in plant_bps:
            if a < bp < t_next:
                ok &= rk4_hold(q, qd, tau, a, bp, substeps, P, geom, A, a1, a2, a3, a4, qs, vs,
                               D, Cm, G, L, rhs)
                nfev += 4 * substeps
                a = bp
        ok &= rk4_hold(q, qd, tau, a, t_next, substeps, P, geom, A, a1, a2, a3, a4, qs, vs, D,
                       Cm, G, L, rhs)
        nfev += 4 * substeps
        finite = True
        for i in range(n):
            finite &= math.isfinite(q[i]) and math.isfinite(qd[i]) and math.isfinite(z[i])
        for j in range(p):
            finite &= math.isfinite(P_hat[j])
        for j in range(m):
            finite &= math.isfinite(x_f[j])
        if not finite:
            status = NONFINITE
        elif not ok:
            status = NOT_DEFINITE
        if status != OK:
            k_done = k + 1
            break
    for i in range(n):
        metrics[i] = math.sqrt(metrics[i] / n_out)
        x[i] = z[i]
    for j in range(p):
        x[n + j] = P_hat[j]
    for j in range(m):
        x[n + p + j] = x_f[j]
    metrics[4 * n + 1] = V_prev
    metrics[4 * n + 2] = rise
    return status, k_done, nfev


@njit(cache=_CACHE)
def _batch_member(r, e0, e2, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps,
                  plant_bps, P,
                  geom, A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, want_V, LKi, ML,
                  Q_inv, metrics, X_final, status, k_done):
    """Run ``r`` of a batch, exactly as alone (shared by the parallel and the serial batch)."""
    X_final[r] = X0[r]
    u = ref_id[r]
    st, kd, nf = simulate_run(
        q0[r], qd0[r], X_final[r], Qd[u], QDd[u], QDDd[u], h, n_samples, every, substeps,
        plant_bps, P[r], geom, A[r], A_hat_inv[r], K[r], Ki[r], gamma_mode[r], Gamma[r], c[r],
        A_f[r], B_f[r], C_f[r], want_V[r], LKi[r], ML[r], Q_inv[r], False, e0, e2, e2, e2,
        e2, e0, metrics[r])
    status[r] = st
    k_done[r] = kd


@njit(cache=_CACHE, parallel=True)
def simulate_batch(q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps,
                   P, geom, A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, want_V, LKi,
                   ML, Q_inv, metrics, X_final, status, k_done):
    """Runs r = 0..R-1 of :func:`simulate_run` in parallel (Numba threads), metrics only.

    Per-run arrays carry a leading run axis; ``ref_id[r]`` selects the run's reference from
    Qd, QDd, QDDd (U, n_samples + 1, n). Writes metrics (R, 4 n + 3), the final controller state
    X_final (R, n_states), status (R,) and the samples completed (R,). Each run is computed
    exactly as alone, so results do not depend on how runs are grouped or threaded.
    """
    R = q0.shape[0]
    e0 = np.empty(0)
    e2 = np.empty((0, 0))
    for r in prange(R):
        _batch_member(r, e0, e2, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps, P,
                geom, A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, want_V, LKi, ML,
                Q_inv, metrics, X_final, status, k_done)


@njit(cache=_CACHE)
def simulate_batch_serial(q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps,
                          plant_bps, P, geom, A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f,
                          C_f, want_V, LKi, ML, Q_inv, metrics, X_final, status, k_done):
    """:func:`simulate_batch` on the calling thread only (for process and Dask workers, whose
    own threads must not launch Numba's thread pool concurrently)."""
    R = q0.shape[0]
    e0 = np.empty(0)
    e2 = np.empty((0, 0))
    for r in range(R):
        _batch_member(r, e0, e2, q0, qd0, X0, ref_id, Qd, QDd, QDDd, h, n_samples, every, substeps, plant_bps, P,
                geom, A, A_hat_inv, K, Ki, gamma_mode, Gamma, c, A_f, B_f, C_f, want_V, LKi, ML,
                Q_inv, metrics, X_final, status, k_done)
