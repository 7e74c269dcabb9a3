"""The compared laws held to their theory: pd-gravity, slotine-li, composite and
concurrent-learning (adaptarm.control.laws).

- the Lyapunov function of each law that has one does not rise;
- on a waypoint sequence that excites every row (then rests), composite adaptation with the
  least-squares gain and concurrent learning reach M(A_hat A^-1) P (Eq. 24) where the paper's
  gradient law does not;
- on the paper's single cubic the excitation measure reports row 1 not excited, and neither
  identifying law claims row 1 identified;
- slotine-li's guarantee holds for A = a I, and fails (no V, worse tracking, the candidate
  rises) when A is not a multiple of I;
- pd-gravity settles at the predicted steady error under a wrong A;
- the filtered prediction identity a_i tau_f,i = W_i P holds along a run;
- bad keys get a one-line error and exit 2.
"""

from __future__ import annotations

import numpy as np
import pytest

import adaptarm
from adaptarm.analysis.excitation import excitation
from adaptarm.analysis.lyapunov import lyapunov
from adaptarm.cli import main
from adaptarm.control import AdaptiveController
from adaptarm.control import kernels as kn
from adaptarm.control.laws import (
    CompositeController,
    ConcurrentLearningController,
    PDGravityController,
    SlotineLiController,
    ordinary_parameter_map,
)
from adaptarm.errors import ModelError, ScenarioError, SimulationError
from adaptarm.models import PlanarChain, TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.simulation.compiled.engine import simulate_compiled
from adaptarm.simulation.continuous import simulate_continuous
from adaptarm.trajectories import Cubic, Sines, Waypoints

PAPER = TwoLinkPlanar.paper()
P = np.asarray(PAPER.parameters)
PHAT0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])  # Eq. (28)
#: both rows excited, then rest (q_2 = 2 q_1 broken by the second and third moves)
EXCITING = Waypoints([0, 0], [[1, 2], [-0.5, 1], [0.5, -1], [0, 0]], [1.0] * 4)
SINES = Sines(np.zeros(2), [[0.5, 0.3], [0.5, 0.3]], [[0.5, 1.3], [0.8, 1.7]])


def _compiled(ctrl, A, traj, duration, **kw):
    plant = AnalyticPlant(PAPER, np.asarray(A, float))
    return simulate_compiled(
        plant,
        ctrl,
        traj,
        duration=duration,
        rate_hz=1000.0,
        output_dt=kw.pop("output_dt", 0.01),
        substeps=1,
        true_model=PAPER,
        **kw,
    )


def _rel_error(res):
    target = res.target_parameters
    return np.abs(res.P_hat - target).max(axis=1) / np.abs(target).max()


# ------------------------------------------------------------------------ Lyapunov functions
def test_lyapunov_functions_do_not_rise_along_exact_solutions():
    """Continuous-time runs (DOP853, rtol 1e-9): V of composite adaptation (constant Gamma)
    and of slotine-li (A = a I) never rises beyond the integration error, and falls."""
    A = np.array([0.6, 0.6])
    plant = AnalyticPlant(PAPER, A)
    traj = Cubic([0, 0], [1.0, 2.0], 1.0)
    laws = [
        CompositeController(
            PAPER,
            K=[20, 10],
            Ki=[5.0, 5.0],
            Gamma=1.0,
            P_hat0=PHAT0,
            least_squares=False,
            kappa=20.0,
        ),
        SlotineLiController(PAPER, K=[20, 10], Gamma=0.5, P_hat0=PHAT0),
    ]
    for ctrl in laws:
        res = simulate_continuous(
            plant, ctrl, traj, duration=2.0, output_dt=0.005, rtol=1e-9, atol=1e-11
        )
        assert np.all(np.isfinite(res.V)), ctrl.law
        rise = np.diff(res.V).max()
        assert rise <= 1e-6 * res.V[0], (ctrl.law, rise)
        assert res.V[-1] < 0.9 * res.V[0], ctrl.law


def test_concurrent_learning_lyapunov_does_not_rise_in_the_sampled_loop():
    """V of Eq. (A1) does not depend on the stack, so recordings do not make it jump: along the
    sampled loop (1 kHz, zero-order hold, where V is not exactly monotone for any law) it rises
    no more than the paper's gradient law's V on the same run, and falls to 1e-4 of V(0) (the
    parameter part of V is gone: eta -> 0)."""
    ctrl = ConcurrentLearningController(
        PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0, kappa=20.0, stack_size=10
    )
    grad = AdaptiveController(PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0)
    res = _compiled(ctrl, [0.6, 0.8], EXCITING, 5.0, output_dt=0.001)
    ref = _compiled(grad, [0.6, 0.8], EXCITING, 5.0, output_dt=0.001)
    assert np.all(np.isfinite(res.V))
    rise, rise_ref = np.diff(res.V).max(), np.diff(ref.V).max()
    assert 0 < rise_ref < 1e-3 * ref.V[0]
    assert rise <= rise_ref * (1 + 1e-6)
    assert res.V[-1] < 1e-4 * res.V[0] and ref.V[-1] > 1e-2 * ref.V[0]


def test_lyapunov_is_absent_where_the_theory_gives_none():
    A = np.array([0.6, 0.8])
    assert PDGravityController(PAPER, Kp=50.0, Kv=10.0).lyapunov_weights(PAPER, A) is None
    assert SlotineLiController(PAPER, K=10.0).lyapunov_weights(PAPER, A) is None
    ls = CompositeController(PAPER, K=10.0, least_squares=True)
    assert ls.lyapunov_weights(PAPER, A) is None
    res = _compiled(ls, A, Cubic([0, 0], [1, 2], 1.0), 0.1)
    assert np.all(np.isnan(res.V))


def test_least_squares_gain_keeps_each_rows_block_only():
    """Gamma(t) is block-diagonal by rows: the state holds each row's block (sum of m_i^2
    entries, not p^2), and gain() assembles the (p, p) matrix, zero between rows."""
    chain = PlanarChain.example(3)
    for model in (PAPER, chain):
        n, p = model.dof, model.n_parameters
        sizes = [b.stop - b.start for b in model.blocks]
        Gamma = np.diag(np.linspace(0.5, 2.0, p))
        Gamma[model.blocks[0], model.blocks[0]] += 0.1  # a coupled row block
        ls = CompositeController(model, K=10.0, Gamma=Gamma, least_squares=True)
        grad = CompositeController(model, K=10.0, Gamma=Gamma)
        assert ls.n_states - grad.n_states == sum(m * m for m in sizes) < p * p
        assert ls.slice_gain.stop == ls.n_states
        x0 = ls.initial_state()
        assert np.array_equal(ls.gain(x0), Gamma)
        X = np.stack([x0, 2.0 * x0])
        assert ls.gain(X).shape == (2, p, p)
        assert np.array_equal(ls.gain(X)[1], 2.0 * Gamma)
        for b, blk in zip(model.blocks, ls.gain_blocks(X), strict=True):
            assert np.array_equal(blk[0], Gamma[b, b])
        coupled = Gamma.copy()
        coupled[0, p - 1] = coupled[p - 1, 0] = 0.01
        with pytest.raises(ModelError, match="couples rows"):
            ls.gain_state(coupled)
        assert kn.composite_state_size(n, p, False) == n * p + n
        with pytest.raises(ValueError):
            kn.composite_state_size(n, p, True)


# ------------------------------------------------------------ convergence without PE
def test_composite_and_concurrent_learning_reach_eq24_where_gradient_does_not():
    """Four moves that excite both rows, then rest: the identifying laws end within 2 % (LS
    composite) and 0.5 % (concurrent learning) of M(A_hat A^-1) P, the gradient law 20 % off."""
    A = [0.6, 0.8]
    grad = AdaptiveController(PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0)
    comp = CompositeController(
        PAPER, K=[20, 10], Gamma=30.0, P_hat0=PHAT0, kappa=30.0, least_squares=True
    )
    cl = ConcurrentLearningController(
        PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0, kappa=20.0, stack_size=10
    )
    runs = {c.law: _compiled(c, A, EXCITING, 8.0) for c in (grad, comp, cl)}
    errs = {law: _rel_error(res)[-1] for law, res in runs.items()}
    assert errs["adaptive"] > 0.2, errs
    assert errs["composite"] < 0.02, errs
    assert errs["concurrent-learning"] < 0.005, errs
    # and they stay there at rest (no drift after the motion ends at 4 s), claiming both rows
    for law in ("composite", "concurrent-learning"):
        res = runs[law]
        assert _rel_error(res)[res.t >= 5.0].max() < 0.03
        assert res.extra["identified"][-1].all(), (law, res.extra["identification"][-1])
        assert not res.extra["identified"][0].any()


def test_the_filtered_prediction_identity_holds_along_a_run():
    """a_i tau_f,i = W_i P with W = lam_f M(q, q') + S from the controller's own states
    (exact in continuous time; here the continuous engine at rtol 1e-10)."""
    A = np.array([0.6, 0.8])
    ctrl = CompositeController(
        PAPER, K=[20, 10], Gamma=1.0, P_hat0=PHAT0, least_squares=False, lam_f=8.0, kappa=5.0
    )
    plant = AnalyticPlant(PAPER, A)
    traj = Waypoints([0, 0], [[1, 2], [-0.5, 1]], [1.0, 1.0])
    import scipy.integrate

    from adaptarm.simulation.continuous import closed_loop_rhs

    y0 = np.concatenate([np.zeros(4), ctrl.initial_state()])
    sol = scipy.integrate.solve_ivp(
        closed_loop_rhs(plant, ctrl, traj),
        (0, 2.0),
        y0,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=[0.5, 1.0, 1.5, 2.0],
    )
    n = 2
    for y in sol.y.T:
        q, qd, x = y[:n], y[n : 2 * n], y[2 * n :]
        S, tau_f = ctrl.filtered_pairs(x)
        z0 = np.zeros(n)
        M = PAPER.regressor(q, z0, z0, qd) - PAPER.regressor(q, z0, z0, z0)
        W = ctrl.lam_f * M + S
        assert np.abs(tau_f).max() > 0.1
        np.testing.assert_allclose(A * tau_f, W @ P, rtol=1e-6, atol=1e-7)


# --------------------------------------------------------- the paper's single cubic
def test_on_the_paper_cubic_row_1_is_not_excited_and_no_law_claims_it_falsely():
    """The single cubic (q_2 = 2 q_1): the excitation measure reports row 1 never excited by
    the motion. The least-squares composite law does not claim row 1 (and is indeed off);
    concurrent learning records the closed loop's own tracking transient, which does excite
    row 1 a little (excitation with signals="closed-loop"), and claims row 1 only where its
    estimate is in fact within 2 % of M(A_hat A^-1) P: no claim is false."""
    traj = Cubic([0, 0], [1.0, 2.0], 1.0)
    A = [0.6, 0.6]
    comp = CompositeController(
        PAPER, K=[20, 10], Gamma=30.0, P_hat0=PHAT0, kappa=30.0, least_squares=True
    )
    cl = ConcurrentLearningController(
        PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0, kappa=20.0, stack_size=10
    )
    blk = PAPER.blocks[0]
    for ctrl in (comp, cl):
        res = _compiled(ctrl, A, traj, 4.0)
        assert not excitation(res, PAPER).excited[:, 0].any()  # the motion never excites row 1
        err1 = np.abs(res.P_hat[:, blk] - res.target_parameters[blk]).max(axis=1)
        err1 /= np.abs(res.target_parameters[blk]).max()
        claimed = res.extra["identified"][:, 0].astype(bool)
        assert np.all(err1[claimed] < 0.02), ctrl.law  # every claim is true
        if ctrl is comp:
            assert not claimed.any() and err1[-1] > 0.03
        else:
            closed = excitation(res, PAPER, signals="closed-loop", controller=ctrl)
            assert closed.lambda_min[:, 0].max() > 0  # the transient's own excitation
    # the gradient law, with no claim of its own, is far off on row 1
    grad = _compiled(AdaptiveController(PAPER, K=[20, 10], Gamma=2.0, P_hat0=PHAT0), A, traj, 4.0)
    assert np.abs(grad.P_hat[-1, blk] - grad.target_parameters[blk]).max() > 0.1


# ----------------------------------------------------------------------------- slotine-li
def test_slotine_li_uses_the_ordinary_parameters():
    T, theta = ordinary_parameter_map(PAPER)
    assert T.shape == (8, 5)
    np.testing.assert_allclose(theta, [1.66, 0.42, 0.63, 3.75, 1.25])
    np.testing.assert_allclose(T @ theta, P)
    chain = PlanarChain.example(3)
    Tc, thc = ordinary_parameter_map(chain)
    assert Tc.shape[1] == 8  # m2, m3, h1..3, J1..3: each physical parameter once
    np.testing.assert_allclose(Tc @ thc, chain.parameters)
    # the ordinary regressor Y = Psi T reproduces the dynamics with theta
    rng = np.random.default_rng(0)
    q, qd, a, b = rng.normal(size=(4, 2))
    Y = PAPER.regressor(q, qd, a, b) @ T
    np.testing.assert_allclose(
        Y @ theta, PAPER.mass_matrix(q) @ b + PAPER.coriolis_matrix(q, qd) @ a + PAPER.gravity(q)
    )
    # its estimate never leaves the range of T: the copies stay equal
    ctrl = SlotineLiController(PAPER, K=[20, 10], Gamma=0.5, P_hat0=PHAT0)
    res = _compiled(ctrl, [0.6, 0.8], SINES, 2.0)
    for i, j in PAPER.shared_parameters:
        np.testing.assert_allclose(res.P_hat[:, i], res.P_hat[:, j], rtol=1e-12)


@pytest.mark.slow
def test_slotine_li_guarantee_holds_for_a_times_identity_only():
    """A = 0.6 I: V (with a = 0.6) falls along the run and the tracking error is small.
    A = diag(0.6, 1.0): no V exists (none in the Result); the candidate V for either a_i rises
    by far more than the sampled loop's own rounding of the A = a I run, and the tracking
    error is several times larger."""
    ctrl = SlotineLiController(PAPER, K=[20, 10], Gamma=0.5, P_hat0=PHAT0)
    good = _compiled(ctrl, [0.6, 0.6], SINES, 30.0)
    bad = _compiled(ctrl, [0.6, 1.0], SINES, 30.0)
    assert np.all(np.isfinite(good.V)) and np.all(np.isnan(bad.V))
    rise_good = np.diff(good.V).max()
    assert rise_good < 2e-3 * good.V[0]
    assert good.V[-1] < 0.2 * good.V[0]
    for a in (0.6, 1.0):
        V = lyapunov(PAPER, ctrl, np.full(2, a), bad.q, bad.r, bad.z, bad.P_hat)
        assert np.diff(V).max() > 10 * rise_good
    late = good.t > 20.0
    rms_good = np.sqrt(np.mean(good.e[late] ** 2))
    rms_bad = np.sqrt(np.mean(bad.e[late] ** 2))
    assert rms_bad > 3 * rms_good


# ----------------------------------------------------------------------------- pd-gravity
def test_pd_gravity_settles_at_the_predicted_steady_error():
    """Set point [1, 2] held; with A = diag(0.6, 0.8) and A_hat = I the arm rests where
    A [G(q) + Kp e] = G(q): e = Kp^-1 (A^-1 - I) G(q), q = q_d - e; with A = A_hat it rests
    on the set point."""
    traj = Cubic([0, 0], [1.0, 2.0], 1.0)
    ctrl = PDGravityController(PAPER, Kp=[30.0, 20.0], Kv=[15.0, 8.0])
    for A, zero in (([0.6, 0.8], False), ([1.0, 1.0], True)):
        res = _compiled(ctrl, A, traj, 15.0)
        e_pred = ctrl.steady_error([1.0, 2.0], PAPER, np.array(A))
        np.testing.assert_allclose(res.e[-1], e_pred, rtol=1e-6, atol=1e-8)
        assert (np.abs(e_pred).max() < 1e-12) == zero
    assert np.abs(e_pred).max() < 1e-12
    # the error is not small under the wrong A (the case that matters)
    assert np.abs(ctrl.steady_error([1.0, 2.0], PAPER, np.array([0.6, 0.8]))).max() > 0.01


# ------------------------------------------------------------------- engines and options
def test_concurrent_learning_needs_the_sampled_loop():
    ctrl = ConcurrentLearningController(PAPER, K=10.0)
    with pytest.raises(SimulationError, match="needs the sampled-data loop"):
        simulate_continuous(
            AnalyticPlant(PAPER, [0.6, 0.6]), ctrl, Cubic([0, 0], [1, 2], 1.0), duration=0.1
        )


def test_recording_rule_keeps_the_most_informative_points():
    """With the stack full, a point replaces a slot only if the smallest eigenvalue of the
    row's information rises (kernel record_stack); a repeated point is not recorded."""
    model = PAPER
    n, p, s = 2, 8, 3
    ctrl = ConcurrentLearningController(model, K=10.0, stack_size=s, record_tol=0.01)
    L = ctrl.arrays()
    rng = np.random.default_rng(3)
    x = np.zeros(kn.concurrent_state_size(n, p, s))
    work = np.zeros(kn.work_size(n, p))
    oW = 11 * n * p

    def offer(w):
        work[oW : oW + n * p] = w.ravel()
        kn.record_stack_jit(work, n, p, s, L.record_tol, L.rows, L.A_hat_inv, x)

    def lam_min(i):
        counts, W, _ = ctrl.stack(np.concatenate([np.zeros(n + p), x]))
        blk = model.blocks[i]
        w = W[: counts[i], i, blk]
        return np.linalg.eigvalsh(w.T @ w)[0] if counts[i] else 0.0

    for _ in range(3):
        w = np.zeros((n, p))
        w[0, :5] = rng.normal(size=5)
        w[1, 5:] = rng.normal(size=3)
        offer(w)
    before = lam_min(1)
    offer(w)  # the same point again: not new enough
    assert lam_min(1) == before
    for _ in range(20):
        w = np.zeros((n, p))
        w[1, 5:] = rng.normal(size=3)
        offer(w)
        now = lam_min(1)
        assert now >= before - 1e-12
        before = now
    assert before > 0


def test_jacobi_eigenvalue_kernel():
    rng = np.random.default_rng(1)
    for m in (1, 2, 5, 9):
        A = rng.normal(size=(m, m))
        A = A + A.T
        got = kn.sym_min_eig_jit(np.concatenate([[7.0], A.ravel()]), 1, m)
        assert got == pytest.approx(np.linalg.eigvalsh(A)[0], abs=1e-12)


# ----------------------------------------------------------------------- scenario keys
BASE = """[robot]
model = "two-link-paper"
[plant]
input_scaling = [0.6, 0.6]
[trajectory]
kind = "cubic"
qf = [1.0, 2.0]
tf = 1.0
[simulation]
mode = "sampled"
duration = 0.2
"""


@pytest.mark.parametrize(
    "controller, message",
    [
        ('law = "slotine"\nK = 10.0', "controller.law: must be one of"),
        ('law = "pd-gravity"\nKp = [10.0, -1.0]\nKv = 5.0', "controller.Kp"),
        ('law = "pd-gravity"\nKp = 10.0\nKv = 5.0\nK = 3.0', "controller.K: only with law"),
        (
            'law = "slotine-li"\nK = 10.0\ngamma = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]',
            "controller.gamma: must have 5 entries",
        ),
        ('law = "slotine-li"\nK = 10.0\ngamma = -1.0', "controller.gamma"),
        (
            'law = "slotine-li"\nK = 10.0\ninput_scaling_estimate = [1.0, 1.0]',
            "controller.input_scaling_estimate: only with law",
        ),
        (
            'law = "slotine-li"\nK = 10.0\nrobust = { kind = "projection", lower = [0.0, 0.0, 0.0, '
            "0.0, 0.0, 0.0, 0.0, 0.0], upper = [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0] }",
            "controller.robust.kind: projection",
        ),
        (
            'law = "slotine-li"\nK = 10.0\n'
            "initial_parameters = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]",
            "controller.initial_parameters: must give every copy",
        ),
        ('law = "composite"\nK = 10.0\nprediction_filter = -2.0', "controller.prediction_filter"),
        ('law = "composite"\nK = 10.0\ngamma = [1.0, 1.0]', "controller.gamma: must have 8"),
        ('law = "composite"\nK = 10.0\nstack_size = 4', "controller.stack_size: only with law"),
        ('law = "concurrent-learning"\nK = 10.0\nstack_size = 0', "controller.stack_size: must be"),
        (
            'law = "concurrent-learning"\nK = 10.0\nstack_size = 2.5',
            "controller.stack_size: must be",
        ),
        (
            'law = "concurrent-learning"\nK = 10.0\nstack_size = 1e9',
            "controller.stack_size: must be at most 1000 slots per row",
        ),
        ('law = "concurrent-learning"\nK = 10.0\nrecord_tol = 0.0', "controller.record_tol"),
        ('law = "concurrent-learning"\nK = -10.0', "controller.K"),
    ],
)
def test_bad_law_keys_get_one_line_error_and_exit_2(tmp_path, capsys, controller, message):
    path = tmp_path / "s.toml"
    path.write_text(BASE + "[controller]\n" + controller + "\n")
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("adaptarm: error: "), err
    assert message in err[0], err[0]
    assert not out.exists()


def test_concurrent_learning_stack_size_is_bounded_in_the_api():
    from adaptarm.control.laws import MAX_STACK_SIZE

    model = PAPER
    with pytest.raises(ModelError, match=f"at most {MAX_STACK_SIZE} slots per row"):
        ConcurrentLearningController(model, K=10.0, stack_size=10**9)
    # the bound itself is a valid stack (its state is allocated, not refused)
    ctrl = ConcurrentLearningController(model, K=10.0, stack_size=MAX_STACK_SIZE)
    assert ctrl.stack_size == MAX_STACK_SIZE


def test_concurrent_learning_in_continuous_mode_is_a_scenario_error():
    text = (
        BASE.replace('mode = "sampled"\n', "")
        + '[controller]\nlaw = "concurrent-learning"\nK = 10.0\n'
    )
    with pytest.raises(ScenarioError, match="needs simulation.mode = 'sampled'"):
        adaptarm.load_scenario(_toml(text))


def _toml(text):
    import tomllib

    return tomllib.loads(text)


@pytest.mark.parametrize(
    "law, extra",
    [
        ("pd-gravity", "Kp = [30.0, 20.0]\nKv = [15.0, 8.0]"),
        (
            "slotine-li",
            "K = [20.0, 10.0]\ngamma = 0.5\ninitial_parameters = [2.0, 1.0, 0.5, 3.0, 1.6]",
        ),
        ("composite", 'K = [20.0, 10.0]\ngamma = 2.0\nrobust = { kind = "sigma", sigma = 0.1 }'),
        (
            "concurrent-learning",
            "K = [20.0, 10.0]\ngamma = 2.0\nstack_size = 6\nprediction_gain = 10.0",
        ),
    ],
)
def test_each_law_runs_from_a_scenario(law, extra):
    scn = adaptarm.load_scenario(_toml(BASE + f'[controller]\nlaw = "{law}"\n{extra}\n'))
    res = adaptarm.simulate(scn)
    assert res.controller["law"] == law
    assert np.all(np.isfinite(res.q))
    assert res.solver["engine"] == "compiled"


@pytest.mark.parametrize(
    "make",
    [
        lambda: PDGravityController(PAPER, Kp=[30.0, 20.0], Kv=[15.0, 8.0]),
        lambda: SlotineLiController(PAPER, K=[20.0, 10.0], Gamma=0.5, P_hat0=PHAT0),
        lambda: CompositeController(PAPER, K=[20.0, 10.0], Gamma=5.0, P_hat0=PHAT0, kappa=5.0),
        lambda: CompositeController(
            PAPER, K=[20.0, 10.0], Gamma=5.0, P_hat0=PHAT0, kappa=5.0, least_squares=True
        ),
        lambda: ConcurrentLearningController(
            PAPER, K=[20.0, 10.0], Gamma=2.0, P_hat0=PHAT0, kappa=5.0, stack_size=4
        ),
    ],
    ids=["pd-gravity", "slotine-li", "composite", "composite-ls", "concurrent-learning"],
)
def test_each_law_runs_in_the_real_time_controller_compiled_and_python_alike(make):
    """adaptarm.realtime.Controller runs each law in its compiled step; the Python path (the
    law's evaluate and post_update) gives the same torques and state to 1e-12."""
    from adaptarm.realtime import Controller

    traj = EXCITING
    fast = Controller.from_law(make(), traj)
    slow = Controller.from_law(make(), traj)
    assert fast._fast is not None
    slow._fast = None
    rng = np.random.default_rng(2)
    for k in range(400):
        t = k * 1e-3
        ref = traj(t)
        q = ref.q_d + 0.01 * np.sin(3 * t + np.arange(2))
        qd = ref.qd_d + 0.02 * rng.normal(size=2)
        np.testing.assert_allclose(fast.step(t, q, qd), slow.step(t, q, qd), rtol=1e-12, atol=1e-12)
    a, b = fast.state(), slow.state()
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "law",
    [
        "adaptive",
        "non-adaptive",
        "computed-torque",
        "pd-gravity",
        "slotine-li",
        "composite",
        "concurrent-learning",
    ],
)
def test_controller_section_takes_the_keys_the_catalogue_declares(law):
    """Each law's validated [controller] holds the common keys and exactly the keys its catalogue
    entry declares; a key only other laws take is refused naming those laws."""
    from adaptarm.control.catalogue import CATALOGUE, LAW_KEYS

    entry = CATALOGUE[law]
    gains = {"Kp": 25.0, "Kv": 10.0} if "Kp" in entry.keys else {"K": 10.0}
    sim = (
        {"mode": "sampled", "duration": 1.0} if law == "concurrent-learning" else {"duration": 1.0}
    )
    raw = {
        "controller": {"law": law, **gains},
        "trajectory": {"qf": [0.5, 0.5], "tf": 0.5},
        "simulation": sim,
    }
    ctrl = adaptarm.load_scenario(raw)["controller"]
    extra = {"initial_parameter_scale"} if "initial_parameters" in entry.keys else set()
    assert set(ctrl) == {"law", "friction", "filter"} | set(entry.keys) | extra
    assert isinstance(
        adaptarm.scenario.build_controller(ctrl, TwoLinkPlanar.paper()),
        type(adaptarm.scenario.build(adaptarm.load_scenario(raw)).controller),
    )
    for key, owners in LAW_KEYS.items():
        if key in entry.keys:
            continue
        bad = {"controller": {**raw["controller"], key: 1.0}}
        with pytest.raises(ScenarioError) as info:
            adaptarm.load_scenario({**raw, **bad})
        assert str(info.value) == (
            f"controller.{key}: only with law = " + " or ".join(repr(o) for o in owners)
        )
        assert law not in owners
