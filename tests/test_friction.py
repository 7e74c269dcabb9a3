"""Joint friction and armature: extra row-decoupled columns in Psi, the same law in the analytic
and Pinocchio plants, the Lyapunov balance with friction, and the benefit of the columns."""

import numpy as np
import pytest
import scipy.integrate

import adaptarm
from adaptarm.errors import ModelError
from adaptarm.models import TwoLinkPlanar, get_model
from adaptarm.models.friction import WithFriction, coulomb_law
from adaptarm.plants import AnalyticPlant


def _states(rng, n, k=20):
    for _ in range(k):
        yield (
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 2, n),
            rng.normal(0, 2, n),
            rng.normal(0, 5, n),
        )


def _models():
    yield TwoLinkPlanar.paper()
    pytest.importorskip("pinocchio")
    yield get_model("ur5")


@pytest.mark.parametrize("which", [0, 1])
def test_friction_regressor_identity_and_blocks(which):
    base = list(_models())[which]
    n = base.dof
    rng = np.random.default_rng(0)
    Fv, Fc, Ia = rng.uniform(0, 1, n), rng.uniform(0, 2, n), rng.uniform(0, 0.2, n)
    model = WithFriction(base, viscous=Fv, coulomb=Fc, armature=Ia, coulomb_smoothing=0.02)
    assert model.n_parameters == base.n_parameters + 3 * n
    for q, qd, qr_d, qr_dd in _states(rng, n):
        Psi = model.regressor(q, qd, qr_d, qr_dd)
        expected = (
            (base.mass_matrix(q) + np.diag(Ia)) @ qr_dd
            + base.coriolis_matrix(q, qd) @ qr_d
            + base.gravity(q)
            + Fv * qr_d
            + Fc * np.tanh(qd / 0.02)
        )
        np.testing.assert_allclose(
            Psi @ model.parameters, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max()
        )
        for i, blk in enumerate(model.blocks):
            assert np.all(np.delete(Psi[i], np.arange(blk.start, blk.stop)) == 0.0)
        # plant side: D q'' + bias = A tau includes the friction torques with q' itself
        np.testing.assert_allclose(
            model.bias(q, qd), base.bias(q, qd) + Fv * qd + Fc * np.tanh(qd / 0.02), rtol=1e-12
        )


def test_friction_parameters_sit_in_their_joint_block():
    base = TwoLinkPlanar.paper()
    model = WithFriction(base, viscous=[0.1, 0.2], coulomb=[0.3, 0.4], armature=[0.5, 0.6])
    for i in range(2):
        blk = model.parameters[model.blocks[i]]
        np.testing.assert_array_equal(blk[-3:], [[0.5, 0.6][i], [0.1, 0.2][i], [0.3, 0.4][i]])
    assert model.parameter_names[model.blocks[1]][-3:] == ("armature_2", "viscous_2", "coulomb_2")
    # M(L) of Eq. (10) scales the friction columns with their joint
    np.testing.assert_array_equal(model.block_scaling([2.0, 3.0])[model.blocks[1]], 3.0)
    for m in (base, model):  # each row's l_i over its block, every time it is asked
        for scale in ([2.0, 3.0], np.array([0.5, 7.0]), [1.0, 1.0]):
            want = np.concatenate(
                [np.full(b.stop - b.start, float(l)) for b, l in zip(m.blocks, scale, strict=True)]
            )
            np.testing.assert_array_equal(m.block_scaling(scale), want)


def test_bad_friction_values():
    with pytest.raises(ModelError, match="viscous"):
        WithFriction(TwoLinkPlanar.paper(), viscous=[-1.0, 0.0])
    with pytest.raises(ModelError, match="coulomb_smoothing"):
        WithFriction(TwoLinkPlanar.paper(), coulomb_smoothing=0.0)


def test_coulomb_law_tends_to_sign():
    v = np.array([-1.0, -0.1, 0.1, 1.0])
    np.testing.assert_allclose(coulomb_law(v, 1e-3), np.sign(v), atol=1e-12)
    assert coulomb_law(0.0, 0.05) == 0.0


def test_pinocchio_plant_has_the_same_friction_law_as_the_analytic_one():
    pytest.importorskip("pinocchio")
    from adaptarm.plants.pinocchio import PinocchioPlant

    robot = get_model("double-pendulum")
    fric = dict(viscous=[0.02, 0.01], coulomb=[0.05, 0.03], armature=[0.001, 0.002])
    A = [0.7, 1.3]
    pp = PinocchioPlant(robot, A, coulomb_smoothing=0.05, **fric)
    ap = AnalyticPlant(WithFriction(robot, coulomb_smoothing=0.05, **fric), A)
    rng = np.random.default_rng(3)
    for q, qd, tau, _ in _states(rng, 2):
        np.testing.assert_allclose(
            pp.acceleration(0, q, qd, tau), ap.acceleration(0, q, qd, tau), rtol=1e-9
        )


# ------------------------------------------------------------------------ closed loops
#: the paper's P_hat(0) of Eq. (28) for the rigid-body columns
P_HAT0_PAPER = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]


def _paper_arm_with_friction(
    friction_columns,
    *,
    duration=6.0,
    output_dt=0.01,
    K=5.0,
    gamma=0.5,
    rigid_P_hat0=P_HAT0_PAPER,
    rtol=1e-9,
):
    """The paper's arm (A = 0.6 I) on a persistently exciting sines trajectory, with viscous
    and Coulomb friction and armature in the plant; the friction columns start at zero."""
    from adaptarm.trajectories import Sines

    traj = {
        "kind": "sines",
        "offset": [0.5, 1.0],
        "amplitude": [[0.6, 0.3], [0.5, 0.4]],
        "frequency": [[0.3, 0.7], [0.4, 0.9]],
    }
    qd0 = Sines(traj["offset"], traj["amplitude"], traj["frequency"])(0.0).qd_d
    P0 = list(rigid_P_hat0)
    if friction_columns:  # block by block: [p_1, (I_a, F_v, F_c)_1, p_2, (I_a, F_v, F_c)_2]
        P0 = P0[:5] + [0.0] * 3 + P0[5:] + [0.0] * 3
    return {
        "robot": {"model": "two-link-paper"},
        "plant": {
            "input_scaling": [0.6, 0.6],
            "viscous": [0.8, 0.5],
            "coulomb": [0.6, 0.4],
            "armature": [0.1, 0.05],
            "coulomb_smoothing": 0.05,
            "initial_qd": qd0.tolist(),
        },  # start on the trajectory
        "controller": {
            "K": K,
            "gamma": gamma,
            "friction": friction_columns,
            "filter": {"lambda": 5.0},
            "initial_parameters": P0,
        },
        "trajectory": traj,
        "simulation": {
            "duration": duration,
            "output_dt": output_dt,
            "rtol": rtol,
            "atol": rtol * 1e-2,
        },
    }


def test_friction_columns_cancel_plant_friction_exactly():
    """P_hat(0) = M(A_hat A^-1) P including the friction entries: the law of Eq. (17) cancels
    the plant's friction and armature exactly, so a run that starts on the trajectory stays on
    it and the estimates do not move."""
    raw = _paper_arm_with_friction(True, duration=3.0)
    raw["controller"].pop("initial_parameters")
    raw["controller"]["initial_parameter_scale"] = 1.0 / 0.6
    res = adaptarm.simulate(raw)
    assert np.abs(res.e).max() < 1e-8
    np.testing.assert_allclose(res.P_hat[-1], res.P_hat[0], atol=1e-8)
    # the same without friction columns: the unmodelled friction drives the error
    raw = _paper_arm_with_friction(False, duration=3.0)
    raw["controller"]["initial_parameters"] = (np.array(P_RIGID) / 0.6).tolist()
    assert np.abs(adaptarm.simulate(raw).e).max() > 1e-3


P_RIGID = [1.66, 0.42, 0.63, 3.75, 1.25, 0.42, 0.63, 1.25]


def test_friction_columns_reduce_the_final_error():
    """Rigid-body estimates start at their scaled true values, friction is unknown: with the
    friction columns the error keeps shrinking; without them it stays at the friction level."""
    kw = dict(
        duration=10.0,
        K=20.0,
        gamma=20.0,
        rigid_P_hat0=(np.array(P_RIGID) / 0.6).tolist(),
        rtol=1e-7,
    )
    without = adaptarm.simulate(_paper_arm_with_friction(False, **kw))
    with_cols = adaptarm.simulate(_paper_arm_with_friction(True, **kw))
    last = without.t >= without.t[-1] - 2.0
    rms = lambda res: np.sqrt(np.mean(res.e[last] ** 2))  # noqa: E731
    assert rms(with_cols) < 0.3 * rms(without)
    # and the viscous estimates head for their scaled true values M(A_hat A^-1) P (Eq. 24)
    for name in ("viscous_1", "viscous_2"):
        j = with_cols.parameter_names.index(name)
        target = with_cols.target_parameters[j]
        assert abs(with_cols.P_hat[-1, j] - target) < 0.5 * abs(with_cols.P_hat[0, j] - target)


@pytest.mark.slow
def test_friction_columns_help_on_mujoco_too():
    """The same comparison on the MuJoCo plant (damping, frictionloss, armature), whose Coulomb
    friction is MuJoCo's soft constraint rather than the controller's tanh law."""
    pytest.importorskip("mujoco")
    kw = dict(
        duration=10.0,
        K=20.0,
        gamma=20.0,
        rigid_P_hat0=(np.array(P_RIGID) / 0.6).tolist(),
        rtol=1e-7,
    )
    runs = []
    for cols in (False, True):
        raw = _paper_arm_with_friction(cols, **kw)
        raw["plant"]["engine"] = "mujoco"
        runs.append(adaptarm.simulate(raw))
    last = runs[0].t >= runs[0].t[-1] - 2.0
    rms = [np.sqrt(np.mean(r.e[last] ** 2)) for r in runs]
    assert rms[1] < 0.3 * rms[0]


def test_lyapunov_balance_with_friction_columns():
    """With friction columns the proof goes through with extra dissipation r^T F_v r:
    V(0) - V(t) = int r^T (A A_hat^-1 K + F_v) r dt (Coulomb and armature cancel exactly)."""
    res = adaptarm.simulate(_paper_arm_with_friction(True, duration=2.0, output_dt=1e-3))
    L = res.input_scaling / res.input_scaling_estimate
    K = np.asarray(res.controller["K"])
    W = L[:, None] * K + np.diag([0.8, 0.5])
    w = np.einsum("ki,ij,kj->k", res.r, W, res.r)
    dissipated = scipy.integrate.cumulative_trapezoid(w, res.t, initial=0.0)
    drop = res.V[0] - res.V
    np.testing.assert_allclose(drop, dissipated, rtol=0, atol=2e-4 * dissipated[-1])
    assert np.diff(res.V).max() <= 1e-9 * res.V[0]


def test_double_pendulum_example_with_friction_on_pinocchio():
    pytest.importorskip("pinocchio")
    res = adaptarm.simulate("examples/double-pendulum.toml")
    assert res.n_parameters == get_model("double-pendulum").n_parameters + 6
    assert np.abs(res.e[-1]).max() < 1e-4
