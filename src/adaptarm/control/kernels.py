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
:func:`euler_update`      x_{k+1} = x_k + h x'
:func:`post_update`       clip of P_hat to the projection box after an update
:func:`discrete_update`   both: the sampled engines' and the real-time step's update
:func:`all_finite`        the guard: every entry finite
:func:`lyapunov_value`    V of Eq. (A1)
========================  ===========================================================

Filter state-space form (see :mod:`adaptarm.control.filters`): H_i^-1(s) = s + c_i + R_i(s),
R realised by (A_f, B_f, C_f) of total order m (m = 0 for H(s) = 1/(s + lambda)).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba

#: ``LawArrays.law``: the paper's law (Eqs. 17, 18, 23; adaptation off with GAMMA_FROZEN; the
#: Slotine-Li law is this kernel with a row-coupled Gamma), computed torque (Eq. 14), PD plus
#: gravity, composite adaptation, concurrent learning (:mod:`adaptarm.control.laws`)
LAW_ADAPTIVE, LAW_COMPUTED_TORQUE, LAW_PD_GRAVITY, LAW_COMPOSITE, LAW_CONCURRENT = 0, 1, 2, 3, 4
#: ``LawArrays.gamma_mode``: how Eq. (23) reads Gamma (GAMMA_GRADIENT: Gamma not applied,
#: P_hat' is the gradient itself, for a law that applies its own gain afterwards)
GAMMA_FROZEN, GAMMA_DIAGONAL, GAMMA_FULL, GAMMA_GRADIENT = 0, 1, 2, 3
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
#: - ``c`` (n,), ``A_f`` (m, m), ``B_f`` (m, n), ``C_f`` (n, m): H(s) of Eq. (2);
#: - the prediction-error laws (composite, concurrent learning): ``lam_f`` (1/s) the rate of
#:   their filter lam_f / (s + lam_f), ``kappa`` the weight of the prediction error, ``ls`` 1 for
#:   the least-squares gain, ``n_stack`` the history stack's size, ``record_tol`` its novelty
#:   threshold; ``rows`` (n + 1,) the offsets of the row blocks in P (as floats);
#: - ``work`` (:func:`work_size`): writable scratch of the law's kernels (nothing allocates).
LawArrays = namedtuple(
    "LawArrays",
    (
        "law",
        "A_hat_inv",
        "K",
        "Ki",
        "Kp",
        "Kv",
        "gamma_mode",
        "Gamma",
        "robust",
        "robust_gain",
        "P_hat0",
        "lower",
        "upper",
        "eps",
        "width",
        "windup",
        "torque_limit",
        "c",
        "A_f",
        "B_f",
        "C_f",
        "lam_f",
        "kappa",
        "ls",
        "n_stack",
        "record_tol",
        "rows",
        "work",
    ),
)


def work_size(n: int, p: int) -> int:
    """Length of ``LawArrays.work`` for n joints and p parameters: the eleven regressor
    evaluations of :func:`prediction_terms` and the filtered regressor W (n, p each), a (p, p)
    matrix, two p-vectors (the last one g_x) and the evaluations' points (11 x 4
    n-vectors, :func:`momentum_probes`)."""
    return 12 * n * p + p * p + 2 * p + 44 * n


def work_offsets(n: int, p: int):
    """Offsets in ``work``: the k-th regressor at k n p, W, the (p, p) matrix, the p-vector,
    g_x, then the points of :func:`momentum_probes`."""
    np_ = n * p
    oW = 11 * np_
    oG = 12 * np_
    ov = oG + p * p
    og = ov + p
    oz = og + p
    return oW, oG, ov, og, oz


def filter_signals(q, qd, q_d, qd_d, qdd_d, x_f, c, A_f, B_f, C_f, e, ed, r, qr_d, qr_dd, dx_f):
    r"""Error signals of Eqs. (1)-(3) and the filter state derivative.

    e = q_d - q (1); r = e' + c e + C_f x_f (2); q_r' = q_d' + c e + C_f x_f and
    q_r'' = q_d'' + c e' + C_f x_f' (3), with x_f' = A_f x_f + B_f e. For the usual
    H(s) = 1/(s + lambda): r = e' + lambda e, q_r' = q_d' + lambda e, q_r'' = q_d'' + lambda e'.

    Parameters
    ----------
    q, qd, q_d, qd_d, qdd_d : ndarray, shape (n,)
        Measurement and reference at one instant.
    x_f : ndarray, shape (m,) or longer
        Filter state (its first m entries, m the order of A_f).
    c : ndarray, shape (n,)
    A_f, B_f, C_f : ndarray, shapes (m, m), (m, n), (n, m)
    e, ed, r, qr_d, qr_dd : ndarray, shape (n,), outputs
        e, e', r, q_r', q_r''.
    dx_f : ndarray, shape (m,), output
        x_f'.
    """
    n = q.shape[0]
    m = A_f.shape[0]  # x_f may run on into the law's own states: only its first m are H(s)'s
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


def adaptive_law(
    Psi,
    r,
    z,
    P_hat,
    A_hat_inv,
    K,
    Ki,
    gamma_mode,
    Gamma,
    robust,
    robust_gain,
    P_hat0,
    lower,
    upper,
    eps,
    width,
    windup,
    torque_limit,
    g_extra,
    tau,
    dz,
    dP_hat,
):
    r"""Output and state derivative of the paper's controller, Eqs. (17), (18) and (23).

    tau = A_hat^-1 [Psi P_hat + K r + Ki z] (17)-(18); z' = r, or with conditional
    anti-windup z_i' = 0 while |tau_i| > limit_i and r_i (Ki)_ii tau_i > 0;

    P_hat' = Proj(Gamma [Psi^T r_a - l + g_x]) (23), with r_a = r, or r through the dead zone;
    the leakage l = sigma (P_hat - P_hat0) (sigma-modification), nu |r| (P_hat - P_hat0)
    (e-modification) or 0; Proj the smooth box projection or the identity. Adaptation off
    (``gamma_mode`` GAMMA_FROZEN) gives P_hat' = 0 (Sec. 4.2); GAMMA_GRADIENT gives the
    bracket itself, Psi^T r_a - l + g_x, for a caller that applies its own gain (no projection
    then).

    Parameters
    ----------
    Psi : ndarray, shape (n, p)
        Row-decoupled regressor Psi(q, q', q_r', q_r'') of Eqs. (5)-(7).
    r, z : ndarray, shape (n,)
        Composite error (Eq. 2) and its integral.
    P_hat : ndarray, shape (p,)
    A_hat_inv, K, Ki, gamma_mode, Gamma, robust, robust_gain, P_hat0, lower, upper, eps : ndarray
        or int
        The law's gains and robust settings: fields of its :data:`LawArrays`
        (:func:`adaptive_args`), passed one by one (the compiled loop unpacks them once per
        run: a namedtuple read inside the sample loop would cost reference counting on every
        step).
    width, windup, torque_limit : ndarray or int
        Dead-zone width, anti-windup code and torque limit, fields of the same
        :data:`LawArrays`.
    g_extra : ndarray, shape (p,)
        g_x, a further gradient term inside Gamma and the projection: zero for Eq. (23), the
        prediction-error term of composite adaptation or concurrent learning
        (:func:`prediction_terms`). ``Gamma`` may then be the least-squares gain (a state).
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
        g += g_extra[k]
        if mode == GAMMA_FULL:
            for j in range(p):
                dP_hat[j] += Gamma[j, k] * g
        elif mode == GAMMA_GRADIENT:
            dP_hat[k] = g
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


def pd_gravity(Psi, e, ed, r, P_hat, A_hat_inv, Kp, Kv, tau, dz, dP_hat):
    r"""PD plus gravity compensation (Takegaki & Arimoto 1981) with the nominal model and A_hat.

    tau = A_hat^-1 [G_nom(q) + K_p e + K_v e'], G_nom(q) = Psi(q, 0, 0, 0) P_nom (``Psi`` is
    that evaluation, ``P_hat`` holds P_nom); z' = r (reported), P' = 0.
    """
    n = Psi.shape[0]
    p = Psi.shape[1]
    for i in range(n):
        acc = 0.0
        for j in range(p):
            acc += Psi[i, j] * P_hat[j]
        for j in range(n):
            acc += Kp[i, j] * e[j] + Kv[i, j] * ed[j]
        tau[i] = A_hat_inv[i] * acc
        dz[i] = r[i]
    for j in range(p):
        dP_hat[j] = 0.0


#: number of regressor evaluations of :func:`prediction_terms`
N_EVALUATIONS = 11


def momentum_probes(q, qd, points):
    r"""The points of the eleven regressor evaluations of :func:`prediction_terms`, into
    ``points`` (11, 4, n), and the probe step s.

    Evaluation k is Psi(points[k, 0], points[k, 1], points[k, 2], points[k, 3]) =
    Psi(X_k, Y_k, Y_k, Z_k): (X, Y, Z) = (q, 0, q'), (q, 0, 0), (q, q', 0), then (q_c, 0, q')
    and (q_c, 0, 0) at the probes q_c = q + c s q', c = 1, -1, 2, -2.
    s = 1e-3 / max(1, max |q'_i|) (s), so the probes move q by at most 2e-3 rad; the
    five-point central difference of :func:`prediction_terms` then errs by about s^4 / 30
    (truncation) plus 1e-16 / s (rounding) relative: about 1e-13.
    """
    n = q.shape[0]
    vmax = 1.0
    for i in range(n):
        vmax = max(vmax, abs(qd[i]))
    s = 1e-3 / vmax
    for k in range(11):
        c = 0.0
        if k >= 3:
            c = (1.0, -1.0, 2.0, -2.0)[(k - 3) // 2] * s
        vel = k == 0 or (k >= 3 and k % 2 == 1)
        for i in range(n):
            y = qd[i] if k == 2 else 0.0
            points[k, 0, i] = q[i] + c * qd[i]
            points[k, 1, i] = y
            points[k, 2, i] = y
            points[k, 3, i] = qd[i] if vel else 0.0
    return s


def prediction_terms(
    law, work, n, p, step, lam_f, kappa, ls, n_stack, record_tol, rows, A_hat_inv, P_hat, xl, dxl
):
    r"""Filtered regressor, prediction error and the law-state rates of composite adaptation
    and concurrent learning (:mod:`adaptarm.control.laws`); the gradient term goes to
    ``work``'s g_x slot for :func:`adaptive_law`.

    ``work`` holds eleven regressor evaluations (n, p each, flattened, in this order):
    Psi(q, 0, 0, q'), Psi(q, 0, 0, 0), Psi(q, q', q', 0), then Psi(q_c, 0, 0, q') and
    Psi(q_c, 0, 0, 0) at the probes q_c = q + c s q', c = 1, -1, 2, -2
    (:func:`momentum_probes`). With the momentum regressor M(q, w) = Psi(q, 0, 0, w) -
    Psi(q, 0, 0, 0) (M P = D(q) w, row by row), its derivative along the motion by the
    five-point difference N = [8 (M_1 - M_-1) - (M_2 - M_-2)] / (12 s), M_c = M(q_c, q')
    (N P = D'(q, q') q'), and B = Psi(q, q', q', 0) - N,
    the dynamics are Psi(q, q', q', q'') = d/dt M(q, q') + B (exact: D q'' = d/dt(D q') - D' q').
    Filtered by f = lam_f / (s + lam_f), with the state S' = lam_f (B - lam_f M - S), S(0) = 0:

        W = lam_f M + S = f * Psi(q, q', q', q''),  tau_f' = lam_f (tau - tau_f)

    (exact from a start at rest, q'(0) = 0; no q'' anywhere). Row i of Eq. (4) filtered gives
    a_i tau_f,i = W_i P, so ahat_i tau_f,i = W_i M(A_hat A^-1) P: the prediction error
    eps = W P_hat - A_hat tau_f vanishes at the point of Eq. (24).

    Each row's error is normalised, nu_i = 1 / (1 + |W_i|^2) (Ioannou & Sun 1996, normalised
    gradient), which bounds the law's stiffness whatever the size of W.
    Composite (``law`` LAW_COMPOSITE): g_x = -kappa W^T nu eps; with ``ls`` the gain is the
    state Gamma(t) (block-diagonal by rows, as W^T nu W is), Gamma' = -kappa Gamma W^T nu W Gamma.
    Concurrent learning (LAW_CONCURRENT): first :func:`record_stack`, then
    g_x = -kappa sum_k W_k^T nu_k (W_k P_hat - A_hat tau_f,k) over the recorded pairs of each
    row.

    ``xl`` / ``dxl`` are the law's states and their rates: [S (n p), tau_f (n), then with
    ``ls`` Gamma(t) as each row's (m_i, m_i) block, row-major, rows in order (sum m_i^2
    entries, m_i from ``rows``), or the stack: counts (n), last slots (n), W_k (n_stack p:
    each row's block at its place in P), A_hat tau_f,k (n_stack n)]; the rate of tau_f is
    :func:`torque_filter_rate`'s.
    """
    np_ = n * p
    oW, oG, ov, og, _ = work_offsets_jit(n, p)
    inv12s = 1.0 / (12.0 * step)
    for k in range(np_):
        M = work[k] - work[np_ + k]
        m1 = work[3 * np_ + k] - work[4 * np_ + k]
        mm1 = work[5 * np_ + k] - work[6 * np_ + k]
        m2 = work[7 * np_ + k] - work[8 * np_ + k]
        mm2 = work[9 * np_ + k] - work[10 * np_ + k]
        Nd = (8.0 * (m1 - mm1) - (m2 - mm2)) * inv12s
        B = work[2 * np_ + k] - Nd
        S = xl[k]
        work[oW + k] = lam_f * M + S
        dxl[k] = lam_f * (B - lam_f * M - S)
    for j in range(p):
        work[og + j] = 0.0
    ot = np_
    if law == LAW_COMPOSITE:
        for i in range(n):
            acc = 0.0
            ww = 0.0
            for j in range(p):
                wij = work[oW + i * p + j]
                acc += wij * P_hat[j]
                ww += wij * wij
            ei = (acc - xl[ot + i] / A_hat_inv[i]) / (1.0 + ww)
            for j in range(p):
                work[og + j] -= kappa * work[oW + i * p + j] * ei
        if ls:
            # Gamma(t) is block-diagonal by rows (W_i is zero outside row i's block): only each
            # row's (m_i, m_i) block is stored, row-major, one after the other
            o = np_ + n
            for i in range(n):
                b0 = int(rows[i])
                m = int(rows[i + 1]) - b0
                wi = oW + i * p + b0
                # u = Gamma_i w_i; Gamma_i' = -kappa nu_i u u^T
                ww = 0.0
                for a in range(m):
                    acc = 0.0
                    for b in range(m):
                        acc += xl[o + a * m + b] * work[wi + b]
                    work[ov + a] = acc
                    ww += work[wi + a] ** 2
                for a in range(m):
                    ua = kappa * work[ov + a] / (1.0 + ww)
                    for b in range(m):
                        dxl[o + a * m + b] = 0.0 - ua * work[ov + b]
                o += m * m
    elif law == LAW_CONCURRENT:
        record_stack_jit(work, n, p, n_stack, record_tol, rows, A_hat_inv, xl)
        oc = np_ + n
        oWs = oc + 2 * n
        oYs = oWs + n_stack * p
        for k in range(oc, oYs + n_stack * n):
            dxl[k] = 0.0
        for i in range(n):
            b0 = int(rows[i])
            b1 = int(rows[i + 1])
            cnt = int(xl[oc + i])
            for k in range(cnt):
                base = oWs + k * p
                acc = 0.0
                ww = 0.0
                for j in range(b0, b1):
                    acc += xl[base + j] * P_hat[j]
                    ww += xl[base + j] ** 2
                ek = (acc - xl[oYs + k * n + i]) / (1.0 + ww)
                for j in range(b0, b1):
                    work[og + j] -= kappa * xl[base + j] * ek


def torque_filter_rate(tau, xl, lam_f, n, p, dxl):
    """tau_f' = lam_f (tau - tau_f): the filtered commanded torque of :func:`prediction_terms`."""
    o = n * p
    for i in range(n):
        dxl[o + i] = lam_f * (tau[i] - xl[o + i])


def prediction_law(Psi, r, z, P_hat, xl, dxl, step, L, tau, dz, dP_hat):
    r"""Composite adaptation or concurrent learning after their regressor evaluations.

    ``Psi`` = Psi(q, q', q_r', q_r'') and ``L.work`` holding the eleven evaluations of
    :func:`prediction_terms` (probe step ``step``): :func:`prediction_terms`, then
    :func:`adaptive_law` with its g_x (and the least-squares gain Gamma(t) from the state when
    ``L.ls``), then :func:`torque_filter_rate`. ``xl``, ``dxl``: the law's states and rates.
    """
    n = Psi.shape[0]
    p = Psi.shape[1]
    work = L.work
    prediction_terms_jit(
        L.law,
        work,
        n,
        p,
        step,
        L.lam_f,
        L.kappa,
        L.ls,
        L.n_stack,
        L.record_tol,
        L.rows,
        L.A_hat_inv,
        P_hat,
        xl,
        dxl,
    )
    _, _, ov, og, _ = work_offsets_jit(n, p)
    gx = work[og : og + p]
    if L.ls:
        # the gradient, then P_hat' = Gamma_i g over each row's block of Gamma(t) (the state)
        adaptive_law_jit(
            Psi,
            r,
            z,
            P_hat,
            L.A_hat_inv,
            L.K,
            L.Ki,
            GAMMA_GRADIENT,
            L.Gamma,
            L.robust,
            L.robust_gain,
            L.P_hat0,
            L.lower,
            L.upper,
            L.eps,
            L.width,
            L.windup,
            L.torque_limit,
            gx,
            tau,
            dz,
            dP_hat,
        )
        rows = L.rows
        o = n * p + n
        for i in range(n):
            b0 = int(rows[i])
            m = int(rows[i + 1]) - b0
            for a in range(m):
                work[ov + a] = dP_hat[b0 + a]
            for a in range(m):
                acc = 0.0
                for b in range(m):
                    acc += xl[o + a * m + b] * work[ov + b]
                dP_hat[b0 + a] = acc
            o += m * m
    else:
        adaptive_law_jit(
            Psi,
            r,
            z,
            P_hat,
            L.A_hat_inv,
            L.K,
            L.Ki,
            L.gamma_mode,
            L.Gamma,
            L.robust,
            L.robust_gain,
            L.P_hat0,
            L.lower,
            L.upper,
            L.eps,
            L.width,
            L.windup,
            L.torque_limit,
            gx,
            tau,
            dz,
            dP_hat,
        )
    torque_filter_rate_jit(tau, xl, L.lam_f, n, p, dxl)


# A constant passed to a compiled kernel that is not inlined has Numba compile that kernel once
# per constant value (the argument is typed as the literal value). bool(...) and int(...) pass a
# plain bool or int, so that jacobi_rotations and _stack_information compile once each.
def sym_eigenvalues(A, o, m):
    """The eigenvalues of the symmetric (m, m) matrix stored row-major in A[o:o + m m], by
    cyclic Jacobi rotations, in place: they end on its diagonal A[o + a (m + 1)]."""
    jacobi_rotations_jit(A, o, m, A, int(0), bool(False))  # noqa: UP018 - one compile (above)


def sym_eigenvectors(A, o, m, V, ov):
    """:func:`sym_eigenvalues` (the same rotations, so the same eigenvalues, on A's diagonal)
    with the eigenvectors accumulated as the columns of the (m, m) matrix V[ov:ov + m m]."""
    for a in range(m):
        for b in range(m):
            V[ov + a * m + b] = 1.0 if a == b else 0.0
    jacobi_rotations_jit(A, o, m, V, ov, bool(True))  # noqa: UP018 - one compile (above)


def jacobi_rotations(A, o, m, V, ov, vectors):
    """Cyclic Jacobi rotations of the symmetric (m, m) matrix at A[o:o + m m] until it is
    diagonal to 1e-30 of its diagonal's energy (at most 60 sweeps), in place; with ``vectors``
    each rotation is also applied to the columns of V[ov:ov + m m]."""
    for _sweep in range(60):
        off = 0.0
        diag = 0.0
        for a in range(m):
            diag += A[o + a * m + a] ** 2
            for b in range(a + 1, m):
                off += A[o + a * m + b] ** 2
        if off <= 1e-30 * diag:
            break
        for a in range(m):
            for b in range(a + 1, m):
                apq = A[o + a * m + b]
                if apq == 0.0:
                    continue
                theta = (A[o + b * m + b] - A[o + a * m + a]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):
                    akp = A[o + k * m + a]
                    akq = A[o + k * m + b]
                    A[o + k * m + a] = c * akp - s * akq
                    A[o + k * m + b] = s * akp + c * akq
                for k in range(m):
                    apk = A[o + a * m + k]
                    aqk = A[o + b * m + k]
                    A[o + a * m + k] = c * apk - s * aqk
                    A[o + b * m + k] = s * apk + c * aqk
                if vectors:
                    for k in range(m):
                        vka = V[ov + k * m + a]
                        vkb = V[ov + k * m + b]
                        V[ov + k * m + a] = c * vka - s * vkb
                        V[ov + k * m + b] = s * vka + c * vkb


def sym_min_eig(A, o, m):
    """Smallest eigenvalue of the symmetric (m, m) matrix at A[o:o + m m] (destroyed)."""
    sym_eigenvalues_jit(A, o, m)
    lo = math.inf
    for a in range(m):
        lo = min(lo, A[o + a * m + a])
    return lo


def rank_and_floor(A, o, m, delta):
    """(rank, smallest eigenvalue above ``delta``) of the symmetric (m, m) matrix at
    A[o:o + m m] (destroyed): the rank counts the eigenvalues above delta (0, inf if none)."""
    sym_eigenvalues_jit(A, o, m)
    rank = 0
    lo = math.inf
    for a in range(m):
        v = A[o + a * m + a]
        if v > delta:
            rank += 1
            lo = min(lo, v)
    return rank, lo


def _stack_information(work, xl, n, p, i, b0, b1, oWs, n_stack, skip, use_new, delta):
    """Information matrix of row i's stack, sum_k w_k w_k^T over its block (slot ``skip``
    left out; with ``use_new`` the candidate in work's W slot added), into work's (p, p) slot
    as an (m, m) row-major matrix; returns its :func:`rank_and_floor` at ``delta``."""
    np_ = n * p
    oW = 11 * np_
    oG = 12 * np_
    m = b1 - b0
    for a in range(m * m):
        work[oG + a] = 0.0
    for k in range(n_stack):
        if k == skip:
            continue
        base = oWs + k * p + b0
        for a in range(m):
            wa = xl[base + a]
            for b in range(m):
                work[oG + a * m + b] += wa * xl[base + b]
    if use_new:
        base = oW + i * p + b0
        for a in range(m):
            wa = work[base + a]
            for b in range(m):
                work[oG + a * m + b] += wa * work[base + b]
    return rank_and_floor_jit(work, oG, m, delta)


def _stack_weakest(work, xl, n, p, b0, b1, oWs, n_stack, delta, ov):
    """:func:`_stack_information` of the whole stack (no slot left out, no candidate): (rank,
    smallest eigenvalue above ``delta``, the column of its eigenvector), the eigenvectors at
    work[ov:ov + m m] (columns)."""
    np_ = n * p
    oG = 12 * np_
    m = b1 - b0
    for a in range(m * m):
        work[oG + a] = 0.0
    for k in range(n_stack):
        base = oWs + k * p + b0
        for a in range(m):
            wa = xl[base + a]
            for b in range(m):
                work[oG + a * m + b] += wa * xl[base + b]
    sym_eigenvectors_jit(work, oG, m, work, ov)
    rank = 0
    lo = math.inf
    col = 0
    for a in range(m):
        v = work[oG + a * m + a]
        if v > delta:
            rank += 1
            if v < lo:
                lo = v
                col = a
    return rank, lo, col


def replaced_count(work, oL, ls, m, oa, ob, nu):
    r"""How many eigenvalues below ``nu`` the information matrix has once one slot's point is
    replaced.

    From the stack's eigen-decomposition F = V diag(l) V^T: in V's basis the replaced matrix
    is diag(l) + a a^T - b b^T (a = V^T w the new point, b = V^T w_k the replaced one; l_j at
    work[oL + j ls], a and b at work[oa:], work[ob:]), and by the inertia of the Schur
    complements of [[D, W], [W^T, -S]] (D = diag(l) - nu I, W = [a, b], S = diag(1, -1)),

    .. math:: \#\{\lambda < \nu\} = \#\{l_j < \nu\} + \#neg(T) - 1,\quad
              T = -S - W^T D^{-1} W \;(2 \times 2),

    O(m) work instead of an eigenvalue search of the (m, m) matrix."""
    neg = 0
    s_aa = 0.0
    s_ab = 0.0
    s_bb = 0.0
    for j in range(m):
        d = work[oL + j * ls] - nu
        if d < 0.0:
            neg += 1
        elif d == 0.0:
            d = 1e-300  # nu on an eigenvalue of F: just above it
        aj = work[oa + j]
        bj = work[ob + j]
        s_aa += aj * aj / d
        s_ab += aj * bj / d
        s_bb += bj * bj / d
    t00 = -1.0 - s_aa
    t11 = 1.0 - s_bb
    det = t00 * t11 - s_ab * s_ab
    if det < 0.0:
        nt = 1
    elif det > 0.0:
        nt = 2 if t00 < 0.0 else 0
    else:
        nt = 1 if t00 + t11 < 0.0 else 0
    return neg + nt - 1


def replaced_floor(work, oL, ls, m, oa, ob, below, delta):
    """The smallest eigenvalue above ``delta`` of :func:`replaced_count`'s matrix, of which
    ``below`` lie below delta: bisection on the count, geometric in (delta, an upper bound of
    every eigenvalue), to 1e-14 relative."""
    hi = 0.0
    for j in range(m):
        hi = max(hi, work[oL + j * ls])
    for j in range(m):
        hi += work[oa + j] ** 2  # diag(l) + a a^T - b b^T <= (max l + |a|^2) I
    hi = hi * (1.0 + 1e-9) + delta
    lo = delta  # count(lo) <= below < below + 1 <= count(hi) = m
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if not lo < mid < hi:
            break
        if replaced_count_jit(work, oL, ls, m, oa, ob, mid) > below:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-14 * hi:
            break
    return hi


def replaced_rank_floor(work, oL, ls, m, oa, ob, delta):
    """(rank, smallest eigenvalue above ``delta``) of :func:`replaced_count`'s matrix, as
    :func:`rank_and_floor` gives them for a matrix itself: the rank counts the eigenvalues
    above delta (0, inf if none)."""
    below = replaced_count_jit(work, oL, ls, m, oa, ob, delta)
    if below >= m:
        return 0, math.inf
    return m - below, replaced_floor_jit(work, oL, ls, m, oa, ob, below, delta)


def project_eigvecs(V, oV, m, x, ox, out, oo):
    """out[oo + c] = sum_a V[oV + a m + c] x[ox + a] for c < m: the coordinates V^T x of the
    m-vector at x[ox:] in the columns of the (m, m) eigenvector matrix at V[oV:]."""
    for c in range(m):
        acc = 0.0
        for a in range(m):
            acc += V[oV + a * m + c] * x[ox + a]
        out[oo + c] = acc


def stack_memo_size(block_sizes, n_stack: int) -> int:
    """Room after ``work``'s scratch (:func:`work_size`) for concurrent learning's memo of
    each row's stack eigen-decomposition (:func:`record_stack`): per row of block size m, a
    flag, m eigenvalues, the (m, m) eigenvectors, the stack's block as it was (m n_stack) and
    its projections on the eigenvectors (m n_stack)."""
    return sum(1 + m + m * m + 2 * m * n_stack for m in block_sizes)


def record_stack(work, n, p, n_stack, record_tol, rows, A_hat_inv, xl):
    r"""The history stack's recording rule (Chowdhary & Johnson 2011), row by row, in place.

    The candidate of row i is its block of the filtered regressor W_i (work's W slot) with
    the torque ahat_i tau_f,i. It is new enough when ||w - w_last||^2 >= ``record_tol`` ||w||^2
    (w_last the row's last recorded point). A new point fills a free slot; with the stack full
    it replaces the slot whose replacement most increases first the rank, then the smallest
    (non-zero) eigenvalue of the row's information matrix sum_k w_k w_k^T, and is dropped if
    none does: the singular-value maximising rule, so the stack's rank and excitation never
    decrease (eigenvalues below 1e-9 of the trace count as zero, and a gain must exceed 1e-6
    relative, so that rounding never decides).

    With the stack of full rank, a slot whose replacement cannot win is skipped without its
    eigenvalues: with v the eigenvector of the stack's smallest eigenvalue, the Rayleigh
    quotient v^T F_k v / v^T v of the replaced information F_k bounds its smallest eigenvalue
    from above, so a slot whose bound (plus 1e-12 of the trace, far above the eigenvalue
    search's rounding) does not clear the current best cannot clear it: the rule picks the
    same slot as the full search.

    Each slot's replacement is evaluated from one eigen-decomposition of the stack's
    information (:func:`replaced_rank_floor`: O(m) per count of eigenvalues below a value,
    instead of an eigenvalue search of the replaced matrix per slot); where the scratch is too
    small for it, by an eigenvalue search per slot.
    """
    np_ = n * p
    oW = 11 * np_
    ot = np_
    oc = np_ + n
    ol = oc + n
    oWs = ol + n
    oYs = oWs + n_stack * p
    oC = 12 * np_ + p * p + 2 * p + 44 * n  # after the scratch of work_size: the rows' memos
    for i in range(n):
        b0 = int(rows[i])
        b1 = int(rows[i + 1])
        nw2 = 0.0
        for j in range(b0, b1):
            nw2 += work[oW + i * p + j] ** 2
        if not nw2 > 0.0:
            continue
        cnt = int(xl[oc + i])
        if cnt > 0:
            last = int(xl[ol + i])
            base = oWs + last * p
            d2 = 0.0
            for j in range(b0, b1):
                d2 += (work[oW + i * p + j] - xl[base + j]) ** 2
            if d2 < record_tol * nw2:
                continue
        if cnt < n_stack:
            slot = cnt
            xl[oc + i] = cnt + 1.0
        else:
            # eigenvalues below delta = 1e-9 of the information's trace count as zero, and a
            # replacement must gain clearly (1e-6 relative): a tie decided by rounding would
            # make engines that round differently record differently
            tr = nw2
            for k in range(n_stack):
                base = oWs + k * p
                for j in range(b0, b1):
                    tr += xl[base + j] ** 2
            delta = 1e-9 * tr
            m = b1 - b0
            # scratch beside the (m, m) slot: the regressor evaluations' part of work, free
            # once W is formed: eigenvectors (m m), a = V^T w, b = V^T w_k (m each), then
            # (v . w_k)^2 per slot
            ov = int(0)  # noqa: UP018 - a plain int: its kernels compile once (above)
            oa = m * m
            ob = oa + m
            od = ob + m
            fast = od + n_stack <= 11 * np_
            prune = False
            oL = 12 * np_  # the stack's eigenvalues: on the (m, m) slot's diagonal, or memo's
            ls = m + 1
            oV = ov
            oB = -1
            if fast:
                # the row's memo of its stack's eigen-decomposition, after the scratch (where
                # the law's work has room for it: stack_memo_size): used while the stack is
                # what it was made from, to the bit
                om = oC
                for i2 in range(i):
                    m2 = int(rows[i2 + 1]) - int(rows[i2])
                    om += 1 + m2 + m2 * m2 + 2 * m2 * n_stack
                memo = om + 1 + m + m * m + 2 * m * n_stack <= work.shape[0]
                if memo:
                    oV = om + 1 + m
                    oS = oV + m * m
                    oB = oS + m * n_stack
                    valid = work[om] == 1.0
                    for k in range(n_stack):
                        if not valid:
                            break
                        base = oWs + k * p + b0
                        for a in range(m):
                            if work[oS + k * m + a] != xl[base + a]:
                                valid = False
                                break
                    if not valid:
                        _stack_weakest_jit(work, xl, n, p, b0, b1, oWs, n_stack, delta, ov)
                        for a in range(m):
                            work[om + 1 + a] = work[oL + a * ls]
                        for a in range(m * m):
                            work[oV + a] = work[ov + a]
                        for k in range(n_stack):
                            base = oWs + k * p + b0
                            for a in range(m):
                                work[oS + k * m + a] = xl[base + a]
                            project_eigvecs_jit(work, oV, m, xl, base, work, oB + k * m)
                        work[om] = 1.0
                    oL = om + 1
                    ls = 1
                    # rank, smallest eigenvalue above delta and its column, as
                    # _stack_weakest gives them (delta is this candidate's)
                    rank = 0
                    best = math.inf
                    col = 0
                    for a in range(m):
                        v = work[oL + a]
                        if v > delta:
                            rank += 1
                            if v < best:
                                best = v
                                col = a
                else:
                    rank, best, col = _stack_weakest_jit(
                        work, xl, n, p, b0, b1, oWs, n_stack, delta, ov
                    )
                prune = rank == m
                project_eigvecs_jit(work, oV, m, work, oW + i * p + b0, work, oa)
            else:
                no_skip, no_new = int(-1), bool(False)  # noqa: UP018 - plain: one compile
                rank, best = _stack_information_jit(
                    work, xl, n, p, i, b0, b1, oWs, n_stack, no_skip, no_new, delta
                )
            vv = 0.0
            vF = 0.0
            dc = 0.0
            margin = 1e-12 * tr
            if prune:
                for a in range(m):
                    va = work[oV + a * m + col]
                    vv += va * va
                    dc += va * work[oW + i * p + b0 + a]
                dc = dc * dc
                for k in range(n_stack):
                    if oB >= 0:
                        d = work[oB + k * m + col]
                    else:
                        base = oWs + k * p + b0
                        d = 0.0
                        for a in range(m):
                            d += work[oV + a * m + col] * xl[base + a]
                    work[od + k] = d * d
                    vF += d * d
            slot = -1
            with_new = bool(True)  # noqa: UP018 - a plain bool: one compile
            for k in range(n_stack):
                if prune and (vF - work[od + k] + dc) / vv + margin <= best * (1.0 + 1e-6) + delta:
                    continue
                if fast:
                    if oB >= 0:
                        obk = oB + k * m
                    else:
                        obk = ob
                        project_eigvecs_jit(work, oV, m, xl, oWs + k * p + b0, work, ob)
                    below = replaced_count_jit(work, oL, ls, m, oa, obk, delta)
                    rk = m - below
                    if rk < rank or rk == 0:
                        continue
                    bar = best * (1.0 + 1e-6) + delta
                    if rk == rank and replaced_count_jit(work, oL, ls, m, oa, obk, bar) > below:
                        continue  # its smallest eigenvalue above delta is below the bar
                    v = replaced_floor_jit(work, oL, ls, m, oa, obk, below, delta)
                else:
                    rk, v = _stack_information_jit(
                        work, xl, n, p, i, b0, b1, oWs, n_stack, k, with_new, delta
                    )
                if rk > rank or (rk == rank and v > best * (1.0 + 1e-6) + delta):
                    rank = rk
                    best = v
                    slot = k
            if slot < 0:
                continue
        base = oWs + slot * p
        for j in range(b0, b1):
            xl[base + j] = work[oW + i * p + j]
        xl[oYs + slot * n + i] = xl[ot + i] / A_hat_inv[i]
        xl[ol + i] = slot


def euler_update(x, dx, h, out):
    """out = x + h dx (forward Euler; ``out`` may be ``x``)."""
    for k in range(x.shape[0]):
        out[k] = x[k] + h * dx[k]


def discrete_update(
    z, P_hat, x_f, dz, dP_hat, dx_f, h, robust, lower, upper, z_out, P_hat_out, x_f_out
):
    """The controller's update over one sample period h, in every sampled engine: forward
    Euler x_{k+1} = x_k + h x' of each part of x = [z, P_hat, x_f] (:func:`euler_update`;
    the outputs may be the inputs), then :func:`post_update` of P_hat (the projection clip)."""
    euler_update_jit(z, dz, h, z_out)
    euler_update_jit(P_hat, dP_hat, h, P_hat_out)
    euler_update_jit(x_f, dx_f, h, x_f_out)
    post_update_jit(P_hat_out, robust, lower, upper)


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


def lyapunov_value(D, r, z, P_hat, P, LKi, ML, Q_inv, q_diagonal, eta):
    r"""V of Eq. (A1): 1/2 (r^T D r + z^T A A_hat^-1 Ki z + eta^T Q^-1 eta), eta = P - M P_hat.

    ``D`` is D(q) of the true model; ``LKi`` = A A_hat^-1 Ki, ``ML`` the diagonal of
    M(A A_hat^-1), ``Q_inv`` = (M(A A_hat^-1) Gamma)^-1 (the law's ``lyapunov_weights``);
    ``q_diagonal`` says that Q_inv is diagonal (:func:`is_diagonal`: then only its diagonal
    is read, which gives the same number, the off-diagonal terms being exact zeros);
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
    if q_diagonal:
        for i in range(p):
            u += eta[i] * (Q_inv[i, i] * eta[i])
    else:
        for i in range(p):
            acc = 0.0
            for j in range(p):
                acc += Q_inv[i, j] * eta[j]
            u += eta[i] * acc
    return 0.5 * (v + w + u)


def is_diagonal(M):
    """True when every off-diagonal entry of the square matrix ``M`` is zero."""
    m = M.shape[0]
    for i in range(m):
        for j in range(m):
            if i != j and M[i, j] != 0.0:
                return False
    return True


# inline="always" (leaf kernels only): the compiled loop pays no call overhead for them, while
# its mid-level functions stay separate so that compilation stays short
_jit = numba.njit(cache=True, inline="always")
filter_signals_jit = _jit(filter_signals)
work_offsets_jit = _jit(work_offsets)
dead_zone_error_jit = _jit(dead_zone_error)
project_rate_jit = _jit(project_rate)
clip_box_jit = _jit(clip_box)
adaptive_law_jit = _jit(adaptive_law)
ct_acceleration_jit = _jit(ct_acceleration)
computed_torque_jit = _jit(computed_torque)
pd_gravity_jit = _jit(pd_gravity)
momentum_probes_jit = _jit(momentum_probes)
project_eigvecs_jit = _jit(project_eigvecs)
torque_filter_rate_jit = _jit(torque_filter_rate)
# mid-level (not inlined: compiled once, called by the inlined ones)
jacobi_rotations_jit = numba.njit(cache=True)(jacobi_rotations)
sym_eigenvalues_jit = numba.njit(cache=True)(sym_eigenvalues)
sym_eigenvectors_jit = numba.njit(cache=True)(sym_eigenvectors)
sym_min_eig_jit = numba.njit(cache=True)(sym_min_eig)
rank_and_floor_jit = numba.njit(cache=True)(rank_and_floor)
_stack_information_jit = numba.njit(cache=True)(_stack_information)
_stack_weakest_jit = numba.njit(cache=True)(_stack_weakest)
replaced_count_jit = numba.njit(cache=True)(replaced_count)
replaced_floor_jit = numba.njit(cache=True)(replaced_floor)
replaced_rank_floor_jit = numba.njit(cache=True)(replaced_rank_floor)
record_stack_jit = numba.njit(cache=True)(record_stack)
prediction_terms_jit = numba.njit(cache=True)(prediction_terms)
prediction_law_jit = numba.njit(cache=True)(prediction_law)
euler_update_jit = _jit(euler_update)
post_update_jit = _jit(post_update)
discrete_update_jit = _jit(discrete_update)
all_finite_jit = _jit(all_finite)
lyapunov_value_jit = _jit(lyapunov_value)
is_diagonal_jit = _jit(is_diagonal)


def stack_laws(laws):
    """Many runs' :data:`LawArrays` (same shapes), or constants of one law of the
    :class:`adaptarm.control.Law` interface, as one of the same type, each field with a
    leading run axis."""
    import numpy as np

    out = {}
    for name in type(laws[0])._fields:
        vals = [getattr(a, name) for a in laws]
        if isinstance(vals[0], (bool, np.bool_)):
            out[name] = np.array(vals, dtype=np.bool_)
        elif isinstance(vals[0], int):
            out[name] = np.array(vals, dtype=np.int64)
        elif isinstance(vals[0], float):
            out[name] = np.array(vals, dtype=float)
        else:
            out[name] = np.ascontiguousarray(np.stack(vals), dtype=float)
            # read-only as each run's own arrays are (``work`` aside): a batch member then has
            # the types of a single run, and the batch reuses that run's compiled loop
            out[name].setflags(write=name in ("work", "probe_points", "probe_values"))
    return type(laws[0])(**out)


def adaptive_args(L: LawArrays) -> tuple:
    """The gain arguments of :func:`adaptive_law` from a :data:`LawArrays`, in order, with
    g_x = 0 (Eq. 23 itself)."""
    import numpy as np

    return (
        L.A_hat_inv,
        L.K,
        L.Ki,
        L.gamma_mode,
        L.Gamma,
        L.robust,
        L.robust_gain,
        L.P_hat0,
        L.lower,
        L.upper,
        L.eps,
        L.width,
        L.windup,
        L.torque_limit,
        np.zeros(L.P_hat0.shape[0]),
    )


def composite_state_size(n: int, p: int, ls: bool, block_sizes=()) -> int:
    """Length of composite adaptation's own states: S (n p), tau_f (n), and with the
    least-squares gain Gamma(t) as each row's block (sum of m_i^2 over the row block sizes
    ``block_sizes``, which must then be n sizes summing to p)."""
    if not ls:
        return n * p + n
    sizes = [int(m) for m in block_sizes]
    if len(sizes) != n or sum(sizes) != p:
        raise ValueError(f"composite_state_size: {n} row blocks summing to {p} needed, got {sizes}")
    return n * p + n + sum(m * m for m in sizes)


def concurrent_state_size(n: int, p: int, n_stack: int) -> int:
    """Length of concurrent learning's own states: S (n p), tau_f (n), counts and last slots
    (n each), the stack's regressors (n_stack p: slot k holds each row's block of W_k at that
    row's place in P) and torques (n_stack n)."""
    return n * p + 3 * n + n_stack * (p + n)
