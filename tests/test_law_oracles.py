"""Oracles for every built-in law: its equations written plainly in NumPy, against ``evaluate``.

The tests that make engines agree compare engines calling the same compiled kernels, so a
wrong equation would agree with itself. Here each law's equations are written again, from the
paper (equation numbers are the paper's) and from the laws' documented sources, as plain
matrix algebra, and compared with ``Controller.evaluate(t, q, qd, ref, x)`` (tau and
x' = [z', P_hat', x_f', the law's own state rates]) at seeded random states, to 1e-12
relative (1e-11 where a five-point difference of D(q) enters; one algorithm checked against
another). Along the closed loop of the true robot, V of Eq. (A1) must then fall exactly as
Theorem 3.1 says (A2)-(A4), which checks the laws against the theory, not only against
their equations typed twice. For the two-link arm of Section 4 the
model itself (D, C, G and Psi of Eq. 25) is written out here too; for the planar three-link
chain the oracles use the model's regressor, checked first against its D, C and G (Eq. 5).
"""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm.control import (
    AdaptiveController,
    CompositeController,
    ComputedTorqueController,
    ConcurrentLearningController,
    ErrorFilter,
    PDGravityController,
    SlotineLiController,
    non_adaptive,
)
from adaptarm.control import kernels as kn
from adaptarm.control.laws import ordinary_parameter_map
from adaptarm.control.robust import BoxProjection, DeadZone, EModification, SigmaModification
from adaptarm.models import get_model
from adaptarm.models.planar_chain import PlanarChain
from adaptarm.signals import Reference

RTOL = 1e-12
#: the prediction-error laws differentiate D(q) along q' by a five-point difference
#: (about 1e-13 relative by their documentation), as the chain's oracle does: a looser bound
#: there (the largest error seen is 1.6e-12 relative)
RTOL_FD = 1e-11

TWO = get_model("two-link-paper")
CHAIN = get_model("planar-3link")
MODELS = {"two-link": TWO, "chain3": CHAIN}


def assert_rel(actual, expected, rtol=RTOL, scale=None):
    """max |actual - expected| <= rtol * scale (scale: max |expected| unless given; a zero
    scale asks exact equality)."""
    a = np.asarray(actual, dtype=float)
    b = np.asarray(expected, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    if a.size == 0:
        return
    s = float(np.max(np.abs(b))) if scale is None else float(scale)
    err = float(np.max(np.abs(a - b)))
    assert err <= rtol * s, f"error {err:.3e} > {rtol:.0e} x {s:.3e}\n{a}\n{b}"


# ------------------------------------------------------------------ the two-link arm, Eq. (25)
def tl_D(q, P):
    """D(q) of Eq. (25), row-decoupled (valid for any P, not only P6 = P2, P7 = P3)."""
    c2 = np.cos(q[1])
    return np.array([[P[0] + 2 * P[2] * c2, P[1] + P[2] * c2], [P[5] + P[6] * c2, P[5]]])


def tl_C(q, qd, P):
    """C(q, q') of Eq. (25)."""
    s2 = np.sin(q[1])
    return np.array([[-P[2] * qd[1] * s2, -P[2] * (qd[0] + qd[1]) * s2], [P[6] * qd[0] * s2, 0.0]])


def tl_G(q, P):
    """G(q) of Eq. (25)."""
    c12 = np.cos(q[0] + q[1])
    return np.array([P[3] * np.cos(q[0]) + P[4] * c12, P[7] * c12])


def tl_Ddot(q, qd, P):
    """d/dt D(q) along q' for Eq. (25)'s D: only c2 moves, (c2)' = -s2 q2'."""
    ds = -np.sin(q[1]) * qd[1]
    return np.array([[2 * P[2] * ds, P[2] * ds], [P[6] * ds, 0.0]])


def tl_Psi(q, qd, v, a):
    """Psi(q, q', q_r' = v, q_r'' = a) of Eqs. (5)-(7) for the two-link arm (Section 4)."""
    c1, c2, s2, c12 = np.cos(q[0]), np.cos(q[1]), np.sin(q[1]), np.cos(q[0] + q[1])
    beta = (2 * a[0] + a[1]) * c2 - (qd[1] * v[0] + (qd[0] + qd[1]) * v[1]) * s2
    gamma = a[0] * c2 + qd[0] * v[0] * s2
    return np.array(
        [[a[0], a[1], beta, c1, c12, 0, 0, 0], [0, 0, 0, 0, 0, a[0] + a[1], gamma, c12]],
        dtype=float,
    )


def tl_momentum(q, w):
    """M(q, w) with M P = D(q) w, row by row (the acceleration columns of Psi)."""
    c2 = np.cos(q[1])
    return np.array(
        [
            [w[0], w[1], (2 * w[0] + w[1]) * c2, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, w[0] + w[1], w[0] * c2, 0],
        ],
        dtype=float,
    )


def tl_B(q, qd):
    """B with B P = C(q, q') q' + G(q) - D'(q, q') q' (so that d/dt(M P) + B P is Eq. 4's left
    side): in row 1 the Coriolis terms cancel exactly, row 2 keeps P7 q1' (q1' + q2') s2."""
    c1, s2, c12 = np.cos(q[0]), np.sin(q[1]), np.cos(q[0] + q[1])
    return np.array(
        [[0, 0, 0, c1, c12, 0, 0, 0], [0, 0, 0, 0, 0, 0, qd[0] * (qd[0] + qd[1]) * s2, c12]],
        dtype=float,
    )


def psi(model, q, qd, v, a):
    """The row-decoupled regressor: written out for the two-link arm, the model's otherwise
    (checked against the model's D, C, G in test_regressor_oracle)."""
    if model is TWO:
        return tl_Psi(q, qd, v, a)
    return np.asarray(model.regressor(q, qd, v, a), dtype=float)


def momentum(model, q, w):
    if model is TWO:
        return tl_momentum(q, w)
    z = np.zeros(model.dof)
    return psi(model, q, z, z, w) - psi(model, q, z, z, z)


# ------------------------------------------------------------------------------ random data
def spd(rng, k, scale=1.0):
    A = rng.normal(size=(k, k))
    return scale * (A @ A.T / k + 0.5 * np.eye(k))


def block_spd(rng, model, scale=1.0):
    """A full symmetric positive definite Gamma, block-diagonal by rows (Theorem 3.1)."""
    p = model.n_parameters
    G = np.zeros((p, p))
    for b in model.blocks:
        k = b.stop - b.start
        G[b, b] = spd(rng, k, scale)
    return G


def block_matrix(rng, model, scale=1.0):
    """(n, p) with row i nonzero only on its own block (as every regressor is)."""
    out = np.zeros((model.dof, model.n_parameters))
    for i, b in enumerate(model.blocks):
        out[i, b] = scale * rng.normal(size=b.stop - b.start)
    return out


def random_point(rng, n):
    q = rng.uniform(-np.pi, np.pi, n)
    qd = rng.uniform(-2.0, 2.0, n)
    ref = Reference(
        rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n), rng.uniform(-5.0, 5.0, n)
    )
    return q, qd, ref


def two_filters(n):
    """A first-order H(s) = 1/(s + lambda_i) and a higher-order diagonal H(s) (n channels)."""
    tfs = [
        ([1.0, 3.0], [1.0, 5.0, 4.0]),  # (s + 3)/((s + 1)(s + 4))
        ([1.0, 3.0, 2.0], [1.0, 7.5, 15.5, 6.0]),  # (s+1)(s+2)/((s+.5)(s+3)(s+4))
        ([1.0], [1.0, 4.0]),
    ]  # 1/(s + 4)
    tfs = tfs[:n]
    return {
        "first-order": ErrorFilter.first_order(np.linspace(3.0, 7.0, n), n),
        "higher-order": ErrorFilter.transfer_functions([t[0] for t in tfs], [t[1] for t in tfs]),
    }, tfs


def random_state(rng, ctrl, P_hat=None):
    """x = [z, P_hat, x_f, law states 0] with z, x_f random and P_hat random near 1."""
    x = ctrl.initial_state()
    x[ctrl.slice_z] = rng.normal(size=ctrl.dof)
    p = ctrl.n_parameters
    x[ctrl.slice_P_hat] = rng.uniform(0.2, 2.0, p) if P_hat is None else P_hat
    x[ctrl.slice_x_f] = rng.normal(size=ctrl.slice_x_f.stop - ctrl.slice_x_f.start)
    return x


# ---------------------------------------------------------------------- Eqs. (1)-(3), filter
def signals_oracle(flt, q, qd, ref, x_f):
    """e = q_d - q (1); r = e' + c e + C_f x_f (2); q_r' = q_d' + c e + C_f x_f,
    q_r'' = q_d'' + c e' + C_f x_f' (3), x_f' = A_f x_f + B_f e, where
    H_i^-1(s) = s + c_i + C_f,i (sI - A_f)^-1 B_f (checked in test_filter_realisation)."""
    e = ref.q_d - q
    ed = ref.qd_d - qd
    dx_f = flt.A_f @ x_f + flt.B_f @ e
    r = ed + flt.c * e + flt.C_f @ x_f
    qr_d = ref.qd_d + flt.c * e + flt.C_f @ x_f
    qr_dd = ref.qdd_d + flt.c * ed + flt.C_f @ dx_f
    return e, ed, r, qr_d, qr_dd, dx_f


@pytest.mark.parametrize("n", [2, 3])
def test_filter_realisation(n):
    """H_i^-1(s) = s + c_i + R_i(s) of Eq. (2): the realisation's transfer function times
    H_i(s) = N_i/D_i is 1 at complex points, and the remainder is diagonal across joints."""
    filters, tfs = two_filters(n)
    flt = filters["higher-order"]
    lam = np.linspace(3.0, 7.0, n)
    fo = filters["first-order"]
    assert fo.order == 0 and np.array_equal(fo.c, lam)  # H = 1/(s + lambda): r = e' + lambda e
    m = flt.order
    assert m == sum(len(den) - 2 for _, den in tfs)
    for s in (0.3 + 1.1j, -0.7 + 2.0j, 5.0 - 0.5j, 1e-3j):
        R = flt.C_f @ np.linalg.solve(s * np.eye(m) - flt.A_f, flt.B_f) if m else np.zeros((n, n))
        for i, (num, den) in enumerate(tfs):
            h_inv = s + flt.c[i] + R[i, i]
            assert abs(h_inv * np.polyval(num, s) / np.polyval(den, s) - 1.0) < 1e-12
            for j in range(n):
                if j != i:
                    assert abs(R[i, j]) < 1e-14
    # hand-divided: (s^2+5s+4)/(s+3) = s + 2 - 2/(s+3); the third order one: s + 4.5 - 3/N
    assert_rel(flt.c[:2], [2.0, 4.5])


def test_filter_normalisation():
    """H_i(s) = N_i/D_i is read up to a common factor (equal leading coefficients): 2/(2s + 8)
    is 1/(s + 4), c = 4 and no state; 3(s + 3)/(3(s + 1)(s + 4)) the realisation of
    (s + 3)/((s + 1)(s + 4)), whose H^-1 = s + 2 - 2/(s + 3)."""
    f = ErrorFilter.transfer_functions([[2.0], [3.0, 9.0]], [[2.0, 8.0], [3.0, 15.0, 12.0]])
    assert f.order == 1
    assert_rel(f.c, [4.0, 2.0])
    for s in (0.5 + 1.0j, -1.0 + 3.0j):
        R = f.C_f @ np.linalg.solve(s * np.eye(1) - f.A_f, f.B_f)
        assert abs(R[1, 1] - (-2.0 / (s + 3.0))) < 1e-13 and abs(R[0, 0]) == 0.0


@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_signals(name, which):
    """e, e', r, q_r', q_r'' and x_f' of Eqs. (1)-(3), through the filter, the controller and
    evaluate (whose z' is r and x_f' the filter's)."""
    model = MODELS[name]
    n = model.dof
    rng = np.random.default_rng(11)
    flt = two_filters(n)[0][which]
    ctrl = PDGravityController(model, Kp=np.ones(n), Kv=np.ones(n), filter=flt)
    for _ in range(5):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl)
        x_f = x[ctrl.slice_x_f]
        e, ed, r, qr_d, qr_dd, dx_f = signals_oracle(flt, q, qd, ref, x_f)
        if which == "first-order":  # the usual H(s) = 1/(s + lambda), written out
            lam = flt.c
            assert_rel(r, (ref.qd_d - qd) + lam * (ref.q_d - q))
            assert_rel(qr_d, ref.qd_d + lam * (ref.q_d - q))
            assert_rel(qr_dd, ref.qdd_d + lam * (ref.qd_d - qd))
        assert_rel(qr_d, qd + r)  # Eq. (3): q_r' = q' + r
        out, dxf = flt.signals(q, qd, ref, x_f)
        for got, want in zip(out, (e, ed, r, qr_d, qr_dd), strict=True):
            assert_rel(got, want)
        assert_rel(dxf, dx_f)
        sig = ctrl.signals(q, qd, ref, x)
        for got, want in zip(sig, (e, ed, r, qr_d, qr_dd), strict=True):
            assert_rel(got, want)
        _, dx = ctrl.evaluate(0.0, q, qd, ref, x)
        assert_rel(dx[ctrl.slice_z], r)
        assert_rel(dx[ctrl.slice_x_f], dx_f)


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_regressor_oracle(name):
    """The oracles' regressor: Psi(q, q', v, a) P = D(q) a + C(q, q') v + G(q) (Eq. 5), the
    two-link one written out (for any row-decoupled P) and equal to the model's."""
    model = MODELS[name]
    n = model.dof
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, qd, v, a = rng.uniform(-2, 2, (4, n))
        Y = psi(model, q, qd, v, a)
        P = model.parameters
        want = model.mass_matrix(q) @ a + model.coriolis_matrix(q, qd) @ v + model.gravity(q)
        assert_rel(Y @ P, want)
        if model is TWO:
            assert_rel(model.regressor(q, qd, v, a), Y)
            Pr = rng.uniform(0.1, 2.0, 8)  # row-decoupled: P6, P7, P8 free
            assert_rel(Y @ Pr, tl_D(q, Pr) @ a + tl_C(q, qd, Pr) @ v + tl_G(q, Pr))
            assert_rel(tl_D(q, P), model.mass_matrix(q))
            assert_rel(tl_C(q, qd, P), model.coriolis_matrix(q, qd))
            assert_rel(tl_G(q, P), model.gravity(q))


# ------------------------------------------------------------- the adaptive law, Eqs. 17-23
def adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x, *, ra=None, leak=None):
    """tau = A_hat^-1 [Psi P_hat + K r + Ki z] (17)-(18), z' = r,
    P_hat' = Gamma [Psi^T r_a - l] (23), Psi = Psi(q, q', q_r', q_r'')."""
    n, p = model.dof, model.n_parameters
    z, P_hat, x_f = x[:n], x[n : n + p], x[n + p :]
    e, ed, r, qr_d, qr_dd, dx_f = signals_oracle(flt, q, qd, ref, x_f[: flt.order])
    Psi = psi(model, q, qd, qr_d, qr_dd)
    tau = (Psi @ P_hat + K @ r + Ki @ z) / A_hat
    g = Psi.T @ (r if ra is None else ra)
    if leak is not None:
        g = g - leak
    return dict(tau=tau, dz=r, dP=Gamma @ g, dx_f=dx_f, r=r, Psi=Psi, P_hat=P_hat)


def law_setup(name, which, seed):
    model = MODELS[name]
    n = model.dof
    rng = np.random.default_rng(seed)
    flt = two_filters(n)[0][which]
    A_hat = rng.uniform(0.5, 2.0, n)
    K = spd(rng, n, 10.0)
    Ki = spd(rng, n, 5.0)
    return model, n, rng, flt, A_hat, K, Ki


def check_law(ctrl, orc, q, qd, ref, x, rtol=RTOL, dP_scale=None):
    tau, dx = ctrl.evaluate(0.0, q, qd, ref, x.copy())
    assert_rel(tau, orc["tau"], rtol)
    assert_rel(dx[ctrl.slice_z], orc["dz"], rtol)
    assert_rel(dx[ctrl.slice_P_hat], orc["dP"], rtol, dP_scale)
    assert_rel(dx[ctrl.slice_x_f], orc["dx_f"], rtol)
    return tau, dx


@pytest.mark.parametrize("gamma", ["diagonal", "block-diagonal", "frozen"])
@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_adaptive(name, which, gamma):
    """AdaptiveController: Eqs. (17)-(18) and (23), with A_hat != I, full K and Ki, and a
    diagonal, full block-diagonal or no adaptation gain (Sec. 4.2's non-adaptive control)."""
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, which, 21)
    p = model.n_parameters
    if gamma == "diagonal":
        Gamma = np.diag(rng.uniform(0.1, 2.0, p))
        ctrl = AdaptiveController(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=np.diag(Gamma), filter=flt)
    elif gamma == "block-diagonal":
        Gamma = block_spd(rng, model)
        ctrl = AdaptiveController(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, filter=flt)
    else:
        Gamma = np.zeros((p, p))
        ctrl = non_adaptive(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=3.0, filter=flt)
    for _ in range(5):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl)
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x)
        _, dx = check_law(ctrl, orc, q, qd, ref, x)
        if gamma == "frozen":
            assert not dx[ctrl.slice_P_hat].any()


# ------------------------------------------------------------ robust modifications of Eq. 23
@pytest.mark.parametrize("gamma", ["diagonal", "block-diagonal"])
@pytest.mark.parametrize("kind", ["sigma", "e-mod"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_leakage(name, kind, gamma):
    """sigma-modification, l = sigma (P_hat - P_hat0), and e-modification,
    l = nu |r|_2 (P_hat - P_hat0): P_hat' = Gamma [Psi^T r - l]."""
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, "higher-order", 31)
    p = model.n_parameters
    Gamma = np.diag(rng.uniform(0.1, 2.0, p)) if gamma == "diagonal" else block_spd(rng, model)
    P_hat0 = rng.uniform(0.5, 1.5, p)
    gain = 0.7
    robust = SigmaModification(gain) if kind == "sigma" else EModification(gain)
    ctrl = AdaptiveController(
        model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, P_hat0=P_hat0, filter=flt, robust=robust
    )
    for _ in range(5):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl)
        r = signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])[2]
        s = gain if kind == "sigma" else gain * np.sqrt(np.sum(r**2))
        leak = s * (x[ctrl.slice_P_hat] - P_hat0)
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x, leak=leak)
        check_law(ctrl, orc, q, qd, ref, x)


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_dead_zone(name):
    """Dead zone: r_a,i = 0 while |r_i| <= w_i, r_i - w_i sign(r_i) outside it;
    P_hat' = Gamma Psi^T r_a. Every joint inside gives P_hat' = 0 exactly; tau is Eq. (17)."""
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, "higher-order", 41)
    Gamma = block_spd(rng, model)
    seen = set()
    for k in range(6):
        q, qd, ref = random_point(rng, n)
        probe = AdaptiveController(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, filter=flt)
        x = random_state(rng, probe)
        r = signals_oracle(flt, q, qd, ref, x[probe.slice_x_f])[2]
        # joints alternately inside and outside (and all inside on the last point)
        inside = np.array([(i + k) % 2 == 0 for i in range(n)]) if k < 5 else np.ones(n, bool)
        width = np.where(inside, 1.5, 0.6) * np.abs(r)
        ctrl = AdaptiveController(
            model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, filter=flt, robust=DeadZone(width)
        )
        ra = np.where(np.abs(r) <= width, 0.0, r - np.sign(r) * width)
        seen.update(zip(inside.tolist(), np.sign(r).tolist(), strict=True))
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x, ra=ra)
        _, dx = check_law(ctrl, orc, q, qd, ref, x, dP_scale=np.abs(orc["dP"]).max())
        if inside.all():
            assert not dx[ctrl.slice_P_hat].any()
    assert {(False, 1.0), (False, -1.0), (True, 1.0), (True, -1.0)} <= seen


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_projection(name):
    """Smooth box projection (Pomet & Praly 1992) of v = Gamma Psi^T r, Gamma diagonal:
    v_j > 0 with P_hat_j > upper_j - eps_j gives v_j clip((upper_j - P_hat_j)/eps_j, 0, 1),
    v_j < 0 with P_hat_j < lower_j + eps_j gives v_j clip((P_hat_j - lower_j)/eps_j, 0, 1),
    otherwise v_j: inside, in the layer (outwards and inwards), on the bound and beyond."""
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, "first-order", 51)
    p = model.n_parameters
    Gamma = np.diag(rng.uniform(0.1, 2.0, p))
    lower = rng.uniform(-3.0, -1.0, p)
    upper = rng.uniform(1.0, 3.0, p)
    layer = 0.05
    eps = layer * (upper - lower)
    ctrl = AdaptiveController(
        model,
        A_hat=A_hat,
        K=K,
        Ki=Ki,
        Gamma=np.diag(Gamma),
        filter=flt,
        robust=BoxProjection(lower, upper, layer=layer),
    )
    # where each component sits, relative to the bound its rate points at
    places = ["interior", "layer-out", "on-bound", "beyond", "layer-in", "layer-out"]
    seen = set()
    for k in range(6):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl)
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x)
        v = orc["dP"]  # no leakage: the unprojected rate does not depend on P_hat
        P_hat = np.empty(p)
        want = v.copy()
        for j in range(p):
            place = places[(j + k) % len(places)]
            out_b, in_b = (upper[j], lower[j]) if v[j] > 0 else (lower[j], upper[j])
            inward = -np.sign(v[j])  # the direction into the box from the bound out_b
            f = rng.uniform(0.1, 0.9)
            if place == "interior":
                P_hat[j] = 0.5 * (lower[j] + upper[j])
            elif place == "layer-out":
                P_hat[j] = out_b + inward * f * eps[j]
                want[j] = v[j] * f
            elif place == "on-bound":
                P_hat[j] = out_b
                want[j] = 0.0
            elif place == "beyond":
                P_hat[j] = out_b - inward * f * eps[j]
                want[j] = 0.0
            else:  # inside the layer of the other bound, moving away from it
                P_hat[j] = in_b - inward * f * eps[j]
            seen.add(place)
        x[ctrl.slice_P_hat] = P_hat
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x)  # tau moves
        assert_rel(orc["dP"], v)
        # the operator as the kernel documents it, next to the hand-placed expectation
        rate = project_oracle(P_hat, v, lower, upper, eps)
        assert_rel(rate, want, 1e-9)
        orc = dict(orc, dP=rate)
        check_law(ctrl, orc, q, qd, ref, x)
        assert ctrl.robust.project_rate(P_hat, v).tolist() == pytest.approx(
            rate.tolist(), rel=1e-14, abs=1e-300
        )
        # the property that keeps Eq. (A1)'s argument: for any P in the inner box,
        # (P_hat - P)^T (projected rate - rate) <= 0
        dP = ctrl.evaluate(0.0, q, qd, ref, x.copy())[1][ctrl.slice_P_hat]
        for P in rng.uniform(lower + eps, upper - eps, (20, p)):
            assert (P_hat - P) @ (dP - v) <= 1e-12 * np.abs(v).max()
        # after a sampled update: P_hat clipped to the box
        y = x.copy()
        ctrl.post_update(y)
        assert np.array_equal(y[ctrl.slice_P_hat], np.minimum(np.maximum(P_hat, lower), upper))
        assert np.array_equal(
            np.delete(y, np.r_[ctrl.slice_P_hat]), np.delete(x, np.r_[ctrl.slice_P_hat])
        )
    assert seen == set(places)


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_conditional_anti_windup(name):
    """Conditional integration: z_i' = 0 while |tau_i| > limit_i and r_i (Ki)_ii tau_i > 0,
    z_i' = r_i otherwise (unsaturated; saturated but pulling back in; (Ki)_ii = 0)."""
    model, n, rng, flt, A_hat, K, _ = law_setup(name, "higher-order", 61)
    p = model.n_parameters
    Gamma = np.diag(rng.uniform(0.1, 2.0, p))
    Ki = np.diag(np.r_[rng.uniform(1.0, 5.0, n - 1), 0.0])  # the last joint without integral
    seen = set()
    for k in range(12):
        q, qd, ref = random_point(rng, n)
        probe = AdaptiveController(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=np.diag(Gamma), filter=flt)
        x = random_state(rng, probe)
        # a large integral with or against r: saturated joints then push out or pull in
        r = signals_oracle(flt, q, qd, ref, x[probe.slice_x_f])[2]
        x[probe.slice_z] = (-1) ** k * 300.0 * np.sign(r)
        orc = adaptive_oracle(model, flt, A_hat, K, Ki, Gamma, q, qd, ref, x)
        tau, r = orc["tau"], orc["r"]
        saturated = np.array([(i + k) % 3 != 0 for i in range(n)])
        limit = np.where(saturated, 0.5, 2.0) * np.abs(tau)
        ctrl = AdaptiveController(
            model,
            A_hat=A_hat,
            K=K,
            Ki=Ki,
            Gamma=np.diag(Gamma),
            filter=flt,
            torque_limit=limit,
            anti_windup="conditional",
        )
        dz = r.copy()
        for i in range(n):
            if abs(tau[i]) > limit[i] and r[i] * Ki[i, i] * tau[i] > 0:
                dz[i] = 0.0
                seen.add("held")
            elif not saturated[i]:
                seen.add("unsaturated")
            elif Ki[i, i] == 0:
                seen.add("no integral")
            else:
                seen.add("pulling in")
        _, dx = check_law(ctrl, dict(orc, dz=dz), q, qd, ref, x)
        assert np.array_equal(dx[ctrl.slice_z] == 0, dz == 0)
    assert seen == {"held", "unsaturated", "no integral", "pulling in"}


# --------------------------------------------------------------- computed torque, PD + gravity
def nominal(model, rng):
    """Nominal parameters (not the truth) and (D, C, G) functions that use them: the two-link
    arm's written out with a row-decoupled P (P6 != P2), a chain with other masses otherwise."""
    if model is TWO:
        P = model.parameters * rng.uniform(0.7, 1.3, 8)
        return P, (lambda q: tl_D(q, P)), (lambda q, qd: tl_C(q, qd, P)), (lambda q: tl_G(q, P))
    other = PlanarChain(
        CHAIN.lengths,
        CHAIN.masses * rng.uniform(0.7, 1.3, 3),
        CHAIN.com * rng.uniform(0.7, 1.3, 3),
        CHAIN.inertias * rng.uniform(0.7, 1.3, 3),
        g=CHAIN.g,
    )
    return (np.array(other.parameters), other.mass_matrix, other.coriolis_matrix, other.gravity)


@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_computed_torque(name, which):
    """Eq. (14): a = q_d'' + Kv e' + Kp e, tau = A_hat^-1 [D(q) a + C(q, q') q' + G(q)] with the
    nominal parameters (D, C, G computed directly, not through Psi); z' = r, P' = 0."""
    model, n, rng, flt, A_hat, _, _ = law_setup(name, which, 71)
    Kp, Kv = spd(rng, n, 30.0), spd(rng, n, 8.0)
    P, D, C, G = nominal(model, rng)
    ctrl = ComputedTorqueController(
        model, A_hat=A_hat, Kp=Kp, Kv=Kv, model_parameters=P, filter=flt
    )
    for _ in range(5):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl, P_hat=P)
        e, ed, r, _, _, dx_f = signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])
        a = ref.qdd_d + Kv @ ed + Kp @ e
        tau = (D(q) @ a + C(q, qd) @ qd + G(q)) / A_hat
        assert_rel(psi(model, q, qd, qd, a) @ P / A_hat, tau)
        check_law(
            ctrl, dict(tau=tau, dz=r, dP=np.zeros(P.size), dx_f=dx_f), q, qd, ref, x, dP_scale=0.0
        )


@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_pd_gravity(name, which):
    """PD plus gravity (Takegaki & Arimoto 1981): tau = A_hat^-1 [G_nom(q) + Kp e + Kv e']."""
    model, n, rng, flt, A_hat, _, _ = law_setup(name, which, 81)
    Kp, Kv = spd(rng, n, 30.0), spd(rng, n, 8.0)
    P, _, _, G = nominal(model, rng)
    ctrl = PDGravityController(model, A_hat=A_hat, Kp=Kp, Kv=Kv, model_parameters=P, filter=flt)
    for _ in range(5):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl, P_hat=P)
        e, ed, r, _, _, dx_f = signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])
        tau = (G(q) + Kp @ e + Kv @ ed) / A_hat
        check_law(
            ctrl, dict(tau=tau, dz=r, dP=np.zeros(P.size), dx_f=dx_f), q, qd, ref, x, dP_scale=0.0
        )


# --------------------------------------------------------------------------------- Slotine-Li
def ordinary_map_oracle(model):
    """T with P = T theta, theta each physical parameter once: for the two-link arm
    theta = [P1..P5] and P6, P7, P8 copy P2, P3, P5; for the chain the labels row<i>_<x>."""
    if model is TWO:
        T = np.zeros((8, 5))
        for j, c in enumerate([0, 1, 2, 3, 4, 1, 2, 4]):
            T[j, c] = 1.0
        return T
    names = model.parameter_names
    first = [nm.split("_", 1)[1] for nm in names[model.blocks[0]]]
    T = np.zeros((len(names), len(first)))
    for j, nm in enumerate(names):
        T[j, first.index(nm.split("_", 1)[1])] = 1.0
    return T


def slotine_li_case(name, which, robust, seed=91):
    model, n, rng, flt, _, K, _ = law_setup(name, which, seed)
    T = ordinary_map_oracle(model)
    assert np.array_equal(ordinary_parameter_map(model)[0], T)
    po = T.shape[1]
    Gamma_o = spd(rng, po)
    theta0 = rng.uniform(0.1, 1.0, po)
    rob = {None: None, "sigma": SigmaModification(0.4), "e-mod": EModification(0.4)}[robust]
    ctrl = SlotineLiController(model, K=K, Gamma=Gamma_o, P_hat0=theta0, filter=flt, robust=rob)
    assert_rel(ctrl.P_hat0, T @ theta0)
    assert_rel(ctrl.Gamma, T @ Gamma_o @ T.T)
    return model, n, rng, flt, K, T, Gamma_o, theta0, ctrl


def slotine_li_points(model, n, rng, flt, T, ctrl, k=5):
    for _ in range(k):
        q, qd, ref = random_point(rng, n)
        theta = rng.uniform(0.2, 2.0, T.shape[1])
        x = random_state(rng, ctrl, P_hat=T @ theta)
        e, ed, r, qr_d, qr_dd, dx_f = signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])
        Y = psi(model, q, qd, qr_d, qr_dd) @ T
        yield q, qd, ref, x, theta, r, Y, dx_f


@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_slotine_li(name, which):
    """Slotine & Li (1987) in the ordinary parameters: Y = Psi T, tau = Y theta_hat + K r,
    theta_hat' = Gamma_o Y^T r; in P_hat = T theta_hat coordinates P_hat' = T theta_hat'."""
    model, n, rng, flt, K, T, Gamma_o, theta0, ctrl = slotine_li_case(name, which, None)
    for q, qd, ref, x, theta, r, Y, dx_f in slotine_li_points(model, n, rng, flt, T, ctrl):
        tau = Y @ theta + K @ r
        check_law(ctrl, dict(tau=tau, dz=r, dP=T @ (Gamma_o @ (Y.T @ r)), dx_f=dx_f), q, qd, ref, x)


@pytest.mark.parametrize("robust", ["sigma", "e-mod"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_slotine_li_leakage_row_coordinates(name, robust):
    """Slotine-Li with a leakage as its documentation states it: the kernel of Eq. (23) with
    Gamma = T Gamma_o T^T, so P_hat' = T Gamma_o T^T [Psi^T r - s (P_hat - P_hat0)] with
    s = sigma or nu |r|, the leakage taken in the row-decoupled coordinates."""
    model, n, rng, flt, K, T, Gamma_o, theta0, ctrl = slotine_li_case(name, "higher-order", robust)
    for q, qd, ref, x, theta, r, Y, dx_f in slotine_li_points(model, n, rng, flt, T, ctrl):
        s = 0.4 if robust == "sigma" else 0.4 * np.linalg.norm(r)
        Psi = psi(model, q, qd, *signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])[3:5])
        dP = T @ Gamma_o @ T.T @ (Psi.T @ r - s * (T @ theta - T @ theta0))
        check_law(ctrl, dict(tau=Y @ theta + K @ r, dz=r, dP=dP, dx_f=dx_f), q, qd, ref, x)


@pytest.mark.xfail(
    strict=True,
    reason=(
        "SlotineLiController applies sigma/e-modification to the row-decoupled copies, "
        "l = s (P_hat - P_hat0), then maps it with Gamma = T Gamma_o T^T: in the ordinary "
        "parameters theta_hat' = Gamma_o [Y^T r - s T^T T (theta_hat - theta_hat0)], so a "
        "physical parameter with c copies (two-link: P2, P3, P5 twice; chain: m3, h2, J2 twice, "
        "h3, J3 three times) "
        "leaks at c times sigma (or nu |r|), not Gamma_o [Y^T r - s (theta_hat - theta_hat0)]"
    ),
)
@pytest.mark.parametrize("robust", ["sigma", "e-mod"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_slotine_li_leakage_ordinary_parameters(name, robust):
    """The textbook leakage of Slotine-Li in its own (ordinary) parameters (Ioannou &
    Kokotovic 1984; Narendra & Annaswamy 1987): theta_hat' = Gamma_o [Y^T r -
    s (theta_hat - theta_hat0)], s = sigma or nu |r|."""
    model, n, rng, flt, K, T, Gamma_o, theta0, ctrl = slotine_li_case(name, "higher-order", robust)
    for q, qd, ref, x, theta, r, Y, dx_f in slotine_li_points(model, n, rng, flt, T, ctrl):
        s = 0.4 if robust == "sigma" else 0.4 * np.linalg.norm(r)
        dtheta = Gamma_o @ (Y.T @ r - s * (theta - theta0))
        check_law(ctrl, dict(tau=Y @ theta + K @ r, dz=r, dP=T @ dtheta, dx_f=dx_f), q, qd, ref, x)


# ------------------------------------------------------------- composite, concurrent learning
def d_dot_fd(D, q, qd):
    """d/dt D(q) along q', by a five-point difference of the mass matrix (about 1e-13)."""
    s = 1e-3 / max(1.0, np.abs(qd).max())
    f = [D(q + c * s * qd) for c in (1, -1, 2, -2)]
    return (8 * (f[0] - f[1]) - (f[2] - f[3])) / (12 * s)


def filtered_oracle(model, q, qd, S, lam_f):
    """W = lam_f M(q, q') + S and S' = lam_f (B - lam_f M - S), with M P = D(q) q' and
    B P = C(q, q') q' + G(q) - D'(q, q') q' (two-link: B written out; the chain: B only
    through its products with parameter vectors, see test_filtered_regressor)."""
    M = momentum(model, q, qd)
    W = lam_f * M + S
    dS = lam_f * (tl_B(q, qd) - lam_f * M - S) if model is TWO else None
    return W, dS


def chain_family(rng, k):
    """k planar chains with CHAIN's geometry (same regressor) and random masses, centres and
    inertias: their P span each row's block."""
    out = []
    for _ in range(k):
        out.append(
            PlanarChain(
                CHAIN.lengths,
                rng.uniform(0.5, 3.0, 3),
                rng.uniform(0.05, 0.3, 3),
                rng.uniform(0.01, 0.2, 3),
                g=CHAIN.g,
            )
        )
    return out


def composite_state(rng, ctrl, model, tau_scale=5.0):
    x = random_state(rng, ctrl)
    n, p = model.dof, model.n_parameters
    sl = ctrl.slice_law
    x[sl.start : sl.start + n * p] = block_matrix(rng, model).ravel()
    x[sl.start + n * p : sl.start + n * p + n] = tau_scale * rng.normal(size=n)
    return x


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_filtered_regressor(name):
    """The identity under composite adaptation and concurrent learning: W P = lam_f D(q) q'
    + S P (M P = D q') and S' P = lam_f (C q' + G - D' q' - lam_f D q' - S P), for the true P
    and (the chain) for chains of other masses, which together span every row's block;
    the two-link arm's S' also against its B written out."""
    model = MODELS[name]
    n, p = model.dof, model.n_parameters
    rng = np.random.default_rng(101)
    lam_f = 7.0
    ctrl = CompositeController(model, K=np.ones(n), Gamma=1.0, lam_f=lam_f, kappa=2.0)
    if model is TWO:
        Ps = [model.parameters] + [rng.uniform(0.1, 2.0, 8) for _ in range(10)]
        dyn = [
            (
                lambda q, P=P: tl_D(q, P),
                lambda q, qd, P=P: tl_C(q, qd, P),
                lambda q, P=P: tl_G(q, P),
            )
            for P in Ps
        ]
    else:
        fam = [CHAIN] + chain_family(rng, 10)
        Ps = [f.parameters for f in fam]
        dyn = [(f.mass_matrix, f.coriolis_matrix, f.gravity) for f in fam]
        # the blocks are spanned: the products determine S' entirely
        for _i, b in enumerate(model.blocks):
            assert np.linalg.matrix_rank(np.array([P[b] for P in Ps])) == b.stop - b.start
    for _ in range(4):
        q, qd, ref = random_point(rng, n)
        x = composite_state(rng, ctrl, model)
        S = ctrl.filtered_pairs(x)[0]
        W, dS_orc = filtered_oracle(model, q, qd, S, lam_f)
        _, dx = ctrl.evaluate(0.0, q, qd, ref, x.copy())
        dS = dx[ctrl.slice_law][: n * p].reshape(n, p)
        for P, (D, C, G) in zip(Ps, dyn, strict=True):
            assert_rel(W @ P, lam_f * D(q) @ qd + S @ P)
            Dd = tl_Ddot(q, qd, P) if model is TWO else d_dot_fd(D, q, qd)
            want = lam_f * (C(q, qd) @ qd + G(q) - Dd @ qd - lam_f * D(q) @ qd - S @ P)
            assert_rel(dS @ P, want, RTOL_FD)
        if dS_orc is not None:
            assert_rel(dS, dS_orc, RTOL_FD)
            assert_rel(
                d_dot_fd(lambda q_: tl_D(q_, model.parameters), q, qd),
                tl_Ddot(q, qd, model.parameters),
                1e-10,
            )


def test_filtered_regressor_along_motion():
    """From rest, W = lam_f M + S with S integrated by evaluate's S' equals
    f * Psi(q, q', q', q'') (f = lam_f / (s + lam_f)) integrated directly, along a smooth
    motion (no closed loop: q(t) given)."""
    from scipy.integrate import solve_ivp

    model = TWO
    n, p = 2, 8
    lam_f = 6.0
    ctrl = CompositeController(model, K=np.ones(n), Gamma=1.0, lam_f=lam_f, kappa=1.0)
    ref = Reference(np.zeros(n), np.zeros(n), np.zeros(n))
    w = np.array([2.0, 3.0])

    def motion(t):  # q'(0) = 0
        return (
            np.array([0.3, -0.2]) + (1 - np.cos(w * t)) * [0.8, 0.6],
            np.sin(w * t) * w * [0.8, 0.6],
            np.cos(w * t) * w**2 * [0.8, 0.6],
        )

    base = ctrl.initial_state()
    sl = ctrl.slice_law

    def rhs(t, y):
        q, qd, qdd = motion(t)
        x = base.copy()
        x[sl.start : sl.start + n * p] = y[: n * p]
        dS = ctrl.evaluate(t, q, qd, ref, x)[1][sl][: n * p]
        dX = lam_f * (tl_Psi(q, qd, qd, qdd).ravel() - y[n * p :])
        return np.r_[dS, dX]

    sol = solve_ivp(rhs, (0.0, 1.5), np.zeros(2 * n * p), method="DOP853", rtol=1e-11, atol=1e-12)
    q, qd, _ = motion(1.5)
    W = lam_f * tl_momentum(q, qd) + sol.y[: n * p, -1].reshape(n, p)
    assert_rel(W, sol.y[n * p :, -1].reshape(n, p), 1e-8)


def prediction_oracle(
    model,
    ctrl,
    flt,
    A_hat,
    K,
    Ki,
    Gamma,
    lam_f,
    kappa,
    q,
    qd,
    ref,
    x,
    *,
    pairs=None,
    leak_fn=None,
    ra_fn=None,
):
    """Composite adaptation (Slotine & Li 1989) in the paper's parameters:
    eps = W P_hat - A_hat tau_f, nu_i = 1 / (1 + |W_i|^2),
    P_hat' = Gamma [Psi^T r_a - l - kappa W^T nu eps], tau_f' = lam_f (tau - tau_f);
    with ``pairs`` (concurrent learning) the prediction term is instead
    -kappa sum_k nu_k w_k (w_k p_i - y_k) over each row's recorded (w_k, y_k)."""
    p = model.n_parameters
    orc = adaptive_oracle(model, flt, A_hat, K, Ki, np.eye(p), q, qd, ref, x)
    S, tau_f = ctrl.filtered_pairs(x)
    W, dS = filtered_oracle(model, q, qd, S, lam_f)
    P_hat, r, Psi = orc["P_hat"], orc["r"], orc["Psi"]
    g = Psi.T @ (r if ra_fn is None else ra_fn(r))
    if leak_fn is not None:
        g = g - leak_fn(r, P_hat)
    if pairs is None:
        nu = 1.0 / (1.0 + np.sum(W**2, axis=1))
        eps = W @ P_hat - A_hat * tau_f
        g = g - kappa * W.T @ (nu * eps)
    else:
        for i, b in enumerate(model.blocks):
            for wk, yk in pairs[i]:
                g[b] -= kappa * wk * (wk @ P_hat[b] - yk) / (1.0 + wk @ wk)
    return dict(
        orc, dP=Gamma @ g, W=W, dS=dS, dtau_f=lam_f * (orc["tau"] - tau_f), S=S, tau_f=tau_f
    )


def check_prediction(ctrl, orc, q, qd, ref, x, model):
    n, p = model.dof, model.n_parameters
    y = x.copy()
    tau, dx = check_law(ctrl, orc, q, qd, ref, y, RTOL_FD)
    law = dx[ctrl.slice_law]
    if orc["dS"] is not None:
        assert_rel(law[: n * p].reshape(n, p), orc["dS"], RTOL_FD)
    assert_rel(law[n * p : n * p + n], orc["dtau_f"], RTOL_FD)
    return law


def project_oracle(P_hat, v, lower, upper, eps):
    """The smooth box projection of a rate v (Pomet & Praly 1992), as in test_projection."""
    rate = v.copy()
    hi = (v > 0) & (P_hat > upper - eps)
    lo = (v < 0) & (P_hat < lower + eps)
    rate[hi] = v[hi] * np.clip((upper - P_hat)[hi] / eps[hi], 0.0, 1.0)
    rate[lo] = v[lo] * np.clip((P_hat - lower)[lo] / eps[lo], 0.0, 1.0)
    return rate


@pytest.mark.parametrize(
    "gamma,robust",
    [
        (g, r)
        for g in ("diagonal", "block-diagonal", "least-squares")
        for r in (None, "sigma", "deadzone")
    ]
    + [("diagonal", "e-mod"), ("diagonal", "projection")],
)
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_composite(name, gamma, robust):
    """CompositeController: tau of Eq. (17), P_hat' = Gamma [Psi^T r - kappa W^T nu eps] (with
    a robust modification inside the bracket), S' and tau_f' of the filters, and with the
    least-squares gain Gamma(t) from the state and Gamma' = -kappa Gamma W^T nu W Gamma."""
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, "higher-order", 111)
    p = model.n_parameters
    lam_f, kappa = 8.0, 1.7
    Gamma0 = np.diag(rng.uniform(0.1, 2.0, p)) if gamma == "diagonal" else block_spd(rng, model)
    P_hat0 = rng.uniform(0.5, 1.5, p)
    sigma = 0.3
    width = 0.5 * np.ones(n)
    lower, upper, layer = np.full(p, 0.1), np.full(p, 2.1), 0.3
    rob = {
        None: None,
        "sigma": SigmaModification(sigma),
        "deadzone": DeadZone(width),
        "e-mod": EModification(sigma),
        "projection": BoxProjection(lower, upper, layer=layer),
    }[robust]
    ctrl = CompositeController(
        model,
        A_hat=A_hat,
        K=K,
        Ki=Ki,
        Gamma=Gamma0,
        P_hat0=P_hat0,
        filter=flt,
        lam_f=lam_f,
        kappa=kappa,
        robust=rob,
        least_squares=gamma == "least-squares",
    )
    leak_fn = {
        "sigma": lambda r, P: sigma * (P - P_hat0),
        "e-mod": lambda r, P: sigma * np.linalg.norm(r) * (P - P_hat0),
    }.get(robust)
    ra_fn = (
        (lambda r: np.where(np.abs(r) <= width, 0.0, r - np.sign(r) * width))
        if robust == "deadzone"
        else None
    )
    if gamma == "least-squares":
        assert np.array_equal(ctrl.gain(ctrl.initial_state()), Gamma0)  # Gamma(0) = Gamma
    for _ in range(4):
        q, qd, ref = random_point(rng, n)
        x = composite_state(rng, ctrl, model)
        Gamma = Gamma0
        if gamma == "least-squares":
            Gamma = block_spd(rng, model)  # Gamma(t), a state: each row's block only
            x[ctrl.slice_gain] = ctrl.gain_state(Gamma)
            assert ctrl.slice_gain.stop - ctrl.slice_gain.start == sum(
                (b.stop - b.start) ** 2 for b in model.blocks
            )
            assert np.array_equal(ctrl.gain(x), Gamma)
        orc = prediction_oracle(
            model,
            ctrl,
            flt,
            A_hat,
            K,
            Ki,
            Gamma,
            lam_f,
            kappa,
            q,
            qd,
            ref,
            x,
            leak_fn=leak_fn,
            ra_fn=ra_fn,
        )
        if robust == "projection":
            P_hat = x[ctrl.slice_P_hat]
            orc["dP"] = project_oracle(P_hat, orc["dP"], lower, upper, layer * (upper - lower))
            assert ((P_hat > upper - 0.6) | (P_hat < lower + 0.6)).any()  # some in the layer
        law = check_prediction(ctrl, orc, q, qd, ref, x, model)
        if gamma == "least-squares":
            W = orc["W"]
            nu = 1.0 / (1.0 + np.sum(W**2, axis=1))
            dG = -kappa * Gamma @ W.T @ np.diag(nu) @ W @ Gamma
            rate = np.zeros(ctrl.n_states)
            rate[ctrl.slice_law] = law
            assert_rel(ctrl.gain(rate), dG, RTOL_FD)  # zero outside the row blocks
        else:
            assert law.size == n * p + n


def concurrent_setup(name, seed, stack_size, record_tol):
    model, n, rng, flt, A_hat, K, Ki = law_setup(name, "higher-order", seed)
    Gamma = block_spd(rng, model)
    lam_f, kappa = 9.0, 2.5
    ctrl = ConcurrentLearningController(
        model,
        A_hat=A_hat,
        K=K,
        Ki=Ki,
        Gamma=Gamma,
        filter=flt,
        lam_f=lam_f,
        kappa=kappa,
        stack_size=stack_size,
        record_tol=record_tol,
    )
    return model, n, rng, flt, A_hat, K, Ki, Gamma, lam_f, kappa, ctrl


def put_stack(ctrl, model, x, counts, last, Ws, Ys):
    """The stack's layout: counts (n), last slots (n), W_k (stack p, each row's block at its
    place in P), A_hat tau_f,k (stack n), after S and tau_f."""
    n, p, s = model.dof, model.n_parameters, ctrl.stack_size
    o = ctrl.slice_law.start + n * p + n
    x[o : o + n] = counts
    x[o + n : o + 2 * n] = last
    x[o + 2 * n : o + 2 * n + s * p] = Ws.ravel()
    x[o + 2 * n + s * p : o + 2 * n + s * p + s * n] = Ys.ravel()
    counts_, W_, Y_ = ctrl.stack(x)
    assert np.array_equal(counts_, counts) and np.array_equal(Y_, Ys)
    for i, b in enumerate(model.blocks):
        assert np.array_equal(W_[:, i, b], Ws[:, b])


def pairs_of(model, counts, Ws, Ys):
    return [
        [(Ws[k, b].copy(), Ys[k, i]) for k in range(int(counts[i]))]
        for i, b in enumerate(model.blocks)
    ]


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_concurrent_given_stack(name):
    """Concurrent learning with a recorded stack and no new point (the candidates are not
    novel): P_hat' = Gamma [Psi^T r - kappa sum_k nu_k W_k^T (W_k P_hat - A_hat tau_f,k)],
    the stack's rates zero and the state untouched."""
    model, n, rng, flt, A_hat, K, Ki, Gamma, lam_f, kappa, ctrl = concurrent_setup(
        name, 121, 6, 1e12
    )
    p, s = model.n_parameters, ctrl.stack_size
    for k in range(4):
        q, qd, ref = random_point(rng, n)
        x = composite_state(rng, ctrl, model)
        counts = np.array([(k + i) % s + 1 for i in range(n)], float)
        Ws = np.zeros((s, p))
        Ys = np.zeros((s, n))
        for i, b in enumerate(model.blocks):
            c = int(counts[i])
            Ws[:c, b] = rng.normal(size=(c, b.stop - b.start))
            Ys[:c, i] = rng.normal(size=c)
        put_stack(ctrl, model, x, counts, counts - 1, Ws, Ys)
        orc = prediction_oracle(
            model,
            ctrl,
            flt,
            A_hat,
            K,
            Ki,
            Gamma,
            lam_f,
            kappa,
            q,
            qd,
            ref,
            x,
            pairs=pairs_of(model, counts, Ws, Ys),
        )
        y = x.copy()
        law = check_prediction(ctrl, orc, q, qd, ref, y, model)
        assert not law[n * p + n :].any()
        ctrl.evaluate(0.0, q, qd, ref, y)
        assert np.array_equal(y, x)  # nothing recorded


def test_concurrent_records_a_point():
    """The recording rule's free-slot branch (Chowdhary & Johnson 2011): a row whose
    candidate W_i (its block) differs from its last point by >= record_tol relative is
    stored in its next slot with A_hat_i tau_f,i, one whose candidate is close to its last
    point is not; P_hat' then includes the new pair."""
    model, n, rng, flt, A_hat, K, Ki, Gamma, lam_f, kappa, ctrl = concurrent_setup(
        "chain3", 131, 6, 0.05
    )
    p, s = model.n_parameters, ctrl.stack_size
    q, qd, ref = random_point(rng, n)
    x = composite_state(rng, ctrl, model)
    S, tau_f = ctrl.filtered_pairs(x)
    W, _ = filtered_oracle(model, q, qd, S, lam_f)
    counts = np.array([2.0, 0.0, 3.0])
    Ws = np.zeros((s, p))
    Ys = np.zeros((s, n))
    b0, b2 = model.blocks[0], model.blocks[2]
    Ws[:2, b0] = rng.normal(size=(2, b0.stop - b0.start))  # row 1: the candidate is new
    Ws[:3, b2] = rng.normal(size=(3, b2.stop - b2.start))
    Ws[1, b2] = W[2, b2] * (1 + 0.1 * rng.normal(size=2))  # row 3: close to its last
    Ys[:2, 0] = rng.normal(size=2)
    Ys[:3, 2] = rng.normal(size=3)
    last = np.array([1.0, 0.0, 1.0])
    assert np.sum((W[2, b2] - Ws[1, b2]) ** 2) < 0.05 * np.sum(W[2, b2] ** 2)
    assert np.sum((W[0, b0] - Ws[1, b0]) ** 2) >= 0.05 * np.sum(W[0, b0] ** 2)
    put_stack(ctrl, model, x, counts, last, Ws, Ys)
    # expected stack after recording: row 1 in slot 2, row 2 (empty) in slot 0
    Ws2, Ys2 = Ws.copy(), Ys.copy()
    Ws2[2, b0] = W[0, b0]
    Ys2[2, 0] = A_hat[0] * tau_f[0]
    b1 = model.blocks[1]
    Ws2[0, b1] = W[1, b1]
    Ys2[0, 1] = A_hat[1] * tau_f[1]
    counts2 = np.array([3.0, 1.0, 3.0])
    x2 = x.copy()
    put_stack(ctrl, model, x2, counts2, np.array([2.0, 0.0, 1.0]), Ws2, Ys2)
    orc = prediction_oracle(
        model,
        ctrl,
        flt,
        A_hat,
        K,
        Ki,
        Gamma,
        lam_f,
        kappa,
        q,
        qd,
        ref,
        x2,
        pairs=pairs_of(model, counts2, Ws2, Ys2),
    )
    y = x.copy()
    tau, dx = ctrl.evaluate(0.0, q, qd, ref, y)  # records in place
    assert_rel(y, x2, RTOL_FD)
    assert_rel(tau, orc["tau"], RTOL_FD)
    assert_rel(dx[ctrl.slice_P_hat], orc["dP"], RTOL_FD)


def stack_choice(stack, w_new):
    """The singular-value maximising replacement (Chowdhary & Johnson 2011) as documented:
    the slot whose replacement by w_new raises the rank of sum_k w_k w_k^T, else its smallest
    eigenvalue above delta = 1e-9 trace by more than 1e-6 relative (+ delta); None: dropped."""
    delta = 1e-9 * (np.sum(stack**2) + w_new @ w_new)

    def rank_floor(ws):
        ev = np.linalg.eigvalsh(ws.T @ ws)
        big = ev[ev > delta]
        return big.size, (big.min() if big.size else np.inf)

    rank, best = rank_floor(stack)
    slot = None
    for k in range(stack.shape[0]):
        ws = stack.copy()
        ws[k] = w_new
        rk, v = rank_floor(ws)
        if rk > rank or (rk == rank and v > best * (1 + 1e-6) + delta):
            rank, best, slot = rk, v, k
    return slot


def test_concurrent_full_stack():
    """The recording rule with full stacks: the candidate replaces the slot chosen by the
    singular-value maximising rule, or is dropped (both cases met), and P_hat' uses the
    stack after the decision."""
    model, n, rng, flt, A_hat, K, Ki, Gamma, lam_f, kappa, ctrl = concurrent_setup(
        "two-link", 141, 4, 1e-6
    )
    p, s = model.n_parameters, ctrl.stack_size
    outcomes = set()
    for k in range(8):
        q, qd, ref = random_point(rng, n)
        x = composite_state(rng, ctrl, model)
        S, tau_f = ctrl.filtered_pairs(x)
        W, _ = filtered_oracle(model, q, qd, S, lam_f)
        Ws = np.zeros((s, p))
        Ys = rng.normal(size=(s, n))
        for i, b in enumerate(model.blocks):
            m = b.stop - b.start
            if k % 2 == 0:  # a rich stack: a candidate that is small in comparison is dropped
                Ws[:, b] = 10 * rng.normal(size=(s, m)) * np.abs(W[i, b]).max()
            else:  # a rank-deficient stack (all along one direction but a small part)
                d = rng.normal(size=m)
                Ws[:, b] = np.outer(rng.normal(size=s), d) + 1e-3 * rng.normal(size=(s, m))
        put_stack(ctrl, model, x, np.full(n, float(s)), np.zeros(n), Ws, Ys)
        Ws2, Ys2 = Ws.copy(), Ys.copy()
        last2 = np.zeros(n)
        for i, b in enumerate(model.blocks):
            slot = stack_choice(Ws[:, b], W[i, b])
            outcomes.add(slot is None)
            if slot is not None:
                Ws2[slot, b] = W[i, b]
                Ys2[slot, i] = A_hat[i] * tau_f[i]
                last2[i] = slot
        x2 = x.copy()
        put_stack(ctrl, model, x2, np.full(n, float(s)), last2, Ws2, Ys2)
        orc = prediction_oracle(
            model,
            ctrl,
            flt,
            A_hat,
            K,
            Ki,
            Gamma,
            lam_f,
            kappa,
            q,
            qd,
            ref,
            x2,
            pairs=pairs_of(model, np.full(n, s), Ws2, Ys2),
        )
        y = x.copy()
        tau, dx = ctrl.evaluate(0.0, q, qd, ref, y)
        assert_rel(y, x2, RTOL_FD)
        assert_rel(dx[ctrl.slice_P_hat], orc["dP"], RTOL_FD)
    assert outcomes == {True, False}


def test_replaced_stack_rank_and_floor_match_numpy_eigenvalues():
    """kernels.replaced_rank_floor, from the stack's eigen-decomposition and the counts of its
    2x2 Schur complement, against NumPy's eigenvalues of the replaced information
    F - w_k w_k^T + w w^T: the same rank (eigenvalues above 1e-9 of the trace) and smallest
    eigenvalue above it to 1e-12 of the trace, on random stacks, rank-deficient ones too."""
    rng = np.random.default_rng(11)
    for trial in range(300):
        m = int(rng.integers(1, 12))
        s = int(rng.integers(1, 2 * m + 2))
        Ws = rng.normal(size=(s, m))
        if trial % 3 == 0:  # points in a subspace
            r = int(rng.integers(1, m + 1))
            Ws = Ws[:, :r] @ rng.normal(size=(r, m))
        w = rng.normal(size=m) * rng.uniform(0.1, 3.0)
        F = Ws.T @ Ws
        lam, V = np.linalg.eigh(F)
        k = int(rng.integers(s))
        ev = np.linalg.eigvalsh(F - np.outer(Ws[k], Ws[k]) + np.outer(w, w))
        tr = np.trace(F) + w @ w
        delta = 1e-9 * tr
        work = np.zeros(m * m + 2 * m)
        work[0 : m * m : m + 1] = lam  # on a diagonal, as record_stack leaves them
        work[m * m : m * m + m] = V.T @ w
        work[m * m + m :] = V.T @ Ws[k]
        rank, floor = kn.replaced_rank_floor_jit(work, 0, m + 1, m, m * m, m * m + m, delta)
        assert rank == (ev > delta).sum(), trial
        if rank:
            assert floor == pytest.approx(ev[ev > delta].min(), abs=1e-12 * tr), trial
        else:
            assert floor == np.inf


@pytest.mark.parametrize("memo", [False, True])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_recording_search_skips_only_slots_that_cannot_win(name, memo):
    """The recording rule's search skips, on a stack of full rank, the slots whose Rayleigh
    bound cannot clear the best so far, and judges the others from the stack's one
    eigen-decomposition: on random full stacks (rank-deficient ones too) and candidates small
    and large, the kernel picks the slot of the full search (stack_choice) or drops the
    candidate as it does (every outcome met). With room for the memo of that decomposition
    (kept in work from one call to the next, so that each trial meets the memo of another
    stack first, then its own), the same."""
    model = MODELS[name]
    n, p, s = model.dof, model.n_parameters, 12
    rng = np.random.default_rng(7)
    rows = np.array([b.start for b in model.blocks] + [p], float)
    oW = 11 * n * p
    oc = n * p + n
    oWs = oc + 2 * n
    outcomes = set()
    sizes = [b.stop - b.start for b in model.blocks]
    extra = kn.stack_memo_size(sizes, s) if memo else 0
    kept = np.zeros(kn.work_size(n, p) + extra)
    for trial in range(60):
        xl = np.zeros(kn.concurrent_state_size(n, p, s))
        work = kept if memo else np.zeros(kn.work_size(n, p))
        Ws = np.zeros((s, p))
        cand = np.zeros((n, p))
        for i, b in enumerate(model.blocks):
            m = b.stop - b.start
            if trial % 4 == 3:  # along one direction but a small part
                Ws[:, b] = np.outer(rng.normal(size=s), rng.normal(size=m)) + 1e-4 * rng.normal(
                    size=(s, m)
                )
            else:
                Ws[:, b] = rng.normal(size=(s, m)) * rng.uniform(0.1, 3.0, (s, 1))
            cand[i, b] = (0.3, 1.0, 3.0)[trial % 3] * rng.normal(size=m)
        xl[oc : oc + n] = s
        xl[oWs : oWs + s * p] = Ws.ravel()
        if memo:  # a first candidate that changes nothing (a multiple of a recorded point)
            other = xl.copy()
            work[oW : oW + n * p] = 0.0
            for i, b in enumerate(model.blocks):
                work[oW + i * p + b.start : oW + i * p + b.stop] = 1e-3 * Ws[0, b]
            kn.record_stack_jit(work, n, p, s, 1e-9, rows, np.ones(n), other)
        work[oW : oW + n * p] = cand.ravel()
        kn.record_stack_jit(work, n, p, s, 1e-9, rows, np.ones(n), xl)
        got = xl[oWs : oWs + s * p].reshape(s, p)
        for i, b in enumerate(model.blocks):
            slot = stack_choice(Ws[:, b], cand[i, b])
            outcomes.add(slot is None)
            want = Ws[:, b].copy()
            if slot is not None:
                want[slot] = cand[i, b]
                assert xl[oc + n + i] == slot
            assert np.array_equal(got[:, b], want), (trial, i, slot)
    assert outcomes == {True, False}


# ----------------------------------------------------------- Eq. (A1) and its derivative (A2)
def true_dynamics(model):
    """(D, C, G, D') of the true robot: written out for the two-link arm."""
    if model is TWO:
        P = model.parameters
        return (
            (lambda q: tl_D(q, P)),
            (lambda q, qd: tl_C(q, qd, P)),
            (lambda q: tl_G(q, P)),
            (lambda q, qd: tl_Ddot(q, qd, P)),
        )
    return (
        model.mass_matrix,
        model.coriolis_matrix,
        model.gravity,
        (lambda q, qd: d_dot_fd(model.mass_matrix, q, qd)),
    )


def v_oracle(model, A, A_hat, Ki, Gamma, q, r, z, P_hat):
    """V of Eq. (A1): 1/2 r^T D r + 1/2 z^T A A_hat^-1 Ki z + 1/2 eta^T Q^-1 eta,
    eta = P - M(A A_hat^-1) P_hat (20), Q = M(A A_hat^-1) Gamma."""
    L = A / A_hat
    ML = np.concatenate([np.full(b.stop - b.start, L[i]) for i, b in enumerate(model.blocks)])
    eta = model.parameters - ML * P_hat
    Q = ML[:, None] * Gamma
    D = true_dynamics(model)[0](q)
    return 0.5 * (r @ D @ r + z @ (L[:, None] * Ki) @ z + eta @ np.linalg.solve(Q, eta))


@pytest.mark.parametrize("gamma", ["diagonal", "block-diagonal"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_lyapunov_value(name, gamma):
    """V of Eq. (A1) as adaptarm.control.lyapunov computes it, against the oracle."""
    from adaptarm.control.lyapunov import lyapunov

    model, n, rng, flt, A_hat, K, _ = law_setup(name, "first-order", 151)
    p = model.n_parameters
    Ki = np.diag(rng.uniform(0.5, 3.0, n))
    Gamma = np.diag(rng.uniform(0.1, 2.0, p)) if gamma == "diagonal" else block_spd(rng, model)
    ctrl = AdaptiveController(model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, filter=flt)
    A = rng.uniform(0.4, 1.6, n)
    N = 4
    q, r, z = rng.normal(size=(3, N, n))
    P_hat = rng.uniform(0.2, 2.0, (N, p))
    V = lyapunov(model, ctrl, A, q, r, z, P_hat)
    want = [v_oracle(model, A, A_hat, Ki, Gamma, q[k], r[k], z[k], P_hat[k]) for k in range(N)]
    assert_rel(V, want)


def v_dot(model, ctrl, A, A_hat, Ki, Gamma, q, qd, ref, x):
    """dV/dt of Eq. (A1) along the closed loop of the true robot, Eq. (4), from what evaluate
    gives (tau, z', P_hat', x_f'): r^T D r' + 1/2 r^T D' r + z^T A A_hat^-1 Ki z'
    - eta^T Q^-1 M(A A_hat^-1) P_hat', with q'' = D^-1 (A tau - C q' - G) and
    r' = q_d'' - q'' + c e' + C_f x_f'. Returns V' and the scale of its terms."""
    D, C, G, Dd = true_dynamics(model)
    tau, dx = ctrl.evaluate(0.0, q, qd, ref, x.copy())
    flt = ctrl.filter
    e, ed, r, _, _, _ = signals_oracle(flt, q, qd, ref, x[ctrl.slice_x_f])
    qdd = np.linalg.solve(D(q), A * tau - C(q, qd) @ qd - G(q))
    rd = ref.qdd_d - qdd + flt.c * ed + flt.C_f @ dx[ctrl.slice_x_f]
    L = A / A_hat
    ML = np.concatenate([np.full(b.stop - b.start, L[i]) for i, b in enumerate(model.blocks)])
    eta = model.parameters - ML * x[ctrl.slice_P_hat]
    Q = ML[:, None] * Gamma
    z = x[ctrl.slice_z]
    terms = [
        r @ D(q) @ rd,
        0.5 * r @ Dd(q, qd) @ r,
        z @ (L[:, None] * Ki) @ dx[ctrl.slice_z],
        -eta @ np.linalg.solve(Q, ML * dx[ctrl.slice_P_hat]),
    ]
    return sum(terms), max(abs(t) for t in terms), r, L


@pytest.mark.parametrize("law", ["adaptive-diagonal", "adaptive-block", "composite", "concurrent"])
@pytest.mark.parametrize("which", ["first-order", "higher-order"])
@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_lyapunov_decrease(name, which, law):
    """Theorem 3.1 against evaluate, with the unknown A != A_hat: along the closed loop
    V' = -r^T A A_hat^-1 K r (A2)-(A4) for the paper's law; composite adaptation adds
    -kappa eps^T L nu eps and concurrent learning -kappa sum_k nu_k eps_k^T L eps_k
    (L = A A_hat^-1) when the filtered pairs are those of the true robot, a_i tau_f,i = W_i P."""
    model, n, rng, flt, A_hat, _, _ = law_setup(name, which, 161)
    p = model.n_parameters
    K = np.diag(rng.uniform(2.0, 20.0, n))
    Ki = np.diag(rng.uniform(0.5, 5.0, n))  # diagonal: A A_hat^-1 Ki symmetric (Thm 3.1 (i))
    Gamma = (
        np.diag(rng.uniform(0.1, 2.0, p)) if law == "adaptive-diagonal" else block_spd(rng, model)
    )
    A = rng.uniform(0.4, 1.6, n)
    lam_f, kappa = 8.0, 1.3
    kw = dict(A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, filter=flt)
    if law.startswith("adaptive"):
        ctrl = AdaptiveController(model, **kw)
    elif law == "composite":
        ctrl = CompositeController(model, lam_f=lam_f, kappa=kappa, **kw)
    else:
        ctrl = ConcurrentLearningController(
            model, lam_f=lam_f, kappa=kappa, stack_size=4, record_tol=1e12, **kw
        )
    P = model.parameters
    for _ in range(4):
        q, qd, ref = random_point(rng, n)
        x = random_state(rng, ctrl)
        extra = 0.0
        if law != "adaptive-diagonal" and law != "adaptive-block":
            x = composite_state(rng, ctrl, model)
            S, _ = ctrl.filtered_pairs(x)
            W, _ = filtered_oracle(model, q, qd, S, lam_f)
            o = ctrl.slice_law.start + n * p
            x[o : o + n] = W @ P / A  # a_i tau_f,i = W_i P
            L = A / A_hat
            if law == "composite":
                nu = 1.0 / (1.0 + np.sum(W**2, axis=1))
                eps = W @ x[ctrl.slice_P_hat] - A_hat * x[o : o + n]
                extra = -kappa * np.sum(L * nu * eps**2)
            else:
                s = ctrl.stack_size
                counts = np.array([(i % s) + 1 for i in range(n)], float)
                Ws = np.zeros((s, p))
                Ys = np.zeros((s, n))
                for i, b in enumerate(model.blocks):
                    for k in range(int(counts[i])):
                        Ws[k, b] = rng.normal(size=b.stop - b.start)
                        Ys[k, i] = Ws[k, b] @ P[b] / L[i]  # A_hat tau_f,k of the true robot
                        ek = Ws[k, b] @ x[ctrl.slice_P_hat][b] - Ys[k, i]
                        extra -= kappa * L[i] * ek**2 / (1.0 + Ws[k, b] @ Ws[k, b])
                put_stack(ctrl, model, x, counts, counts - 1, Ws, Ys)
        vd, scale, r, L = v_dot(model, ctrl, A, A_hat, Ki, Gamma, q, qd, ref, x)
        want = -r @ (L[:, None] * K) @ r + extra
        assert_rel(vd, want, RTOL_FD, scale=max(scale, abs(want)))
        assert vd < 0


@pytest.mark.parametrize("name", ["two-link", "chain3"])
def test_slotine_li_lyapunov_decrease(name):
    """Slotine & Li with A = a I: V = 1/2 r^T D r + 1/(2a) eta^T Gamma_o^-1 eta,
    eta = theta - a theta_hat, and V' = -a r^T K r along the closed loop."""
    model, n, rng, flt, K, T, Gamma_o, theta0, ctrl = slotine_li_case(
        name, "higher-order", None, seed=171
    )
    D, C, G, Dd = true_dynamics(model)
    theta_true = np.linalg.lstsq(T, model.parameters, rcond=None)[0]
    assert_rel(T @ theta_true, model.parameters)
    a = 0.7
    for q, qd, ref, x, theta, r, _Y, _dx_f in slotine_li_points(model, n, rng, flt, T, ctrl, 4):
        tau, dx = ctrl.evaluate(0.0, q, qd, ref, x.copy())
        ed = ref.qd_d - qd
        qdd = np.linalg.solve(D(q), a * tau - C(q, qd) @ qd - G(q))
        rd = ref.qdd_d - qdd + flt.c * ed + flt.C_f @ dx[ctrl.slice_x_f]
        eta = theta_true - a * theta
        dtheta = np.linalg.lstsq(T, dx[ctrl.slice_P_hat], rcond=None)[0]
        terms = [
            r @ D(q) @ rd,
            0.5 * r @ Dd(q, qd) @ r,
            -eta @ np.linalg.solve(Gamma_o, a * dtheta) / a,
        ]
        want = -a * r @ K @ r
        assert_rel(sum(terms), want, RTOL_FD, scale=max(max(map(abs, terms)), abs(want)))
