"""MuJoCo as an independent plant: the same accelerations as Pinocchio's ABA (and as the
paper's analytic two-link arm), gear = a_i, and the Panda closed loop on both engines."""

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("pinocchio")

import adaptarm  # noqa: E402
from adaptarm.models import TwoLinkPlanar, get_model  # noqa: E402
from adaptarm.models.friction import WithFriction  # noqa: E402
from adaptarm.models.robots import BUILTIN_ROBOTS  # noqa: E402
from adaptarm.plants import AnalyticPlant  # noqa: E402
from adaptarm.plants.mujoco import MujocoPlant  # noqa: E402
from adaptarm.plants.pinocchio import PinocchioPlant  # noqa: E402

ROBOTS = sorted(BUILTIN_ROBOTS)


def _compare(p1, p2, rng, n, k=20):
    worst = 0.0
    for _ in range(k):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.normal(0, 2, n)
        tau = rng.normal(0, 10, n)
        a1 = p1.acceleration(0.0, q, qd, tau)
        a2 = p2.acceleration(0.0, q, qd, tau)
        np.testing.assert_allclose(a1, a2, rtol=1e-6, atol=1e-6 * np.abs(a2).max())
        worst = max(worst, np.abs(a1 - a2).max() / np.abs(a2).max())
    return worst


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("friction", [False, True])
def test_mujoco_matches_pinocchio_accelerations(name, friction):
    robot = get_model(name)
    n = robot.dof
    rng = np.random.default_rng(1)
    A = rng.uniform(0.4, 1.6, n)
    extra = {}
    if friction:
        extra = dict(viscous=rng.uniform(0.0, 2.0, n), armature=rng.uniform(0.0, 0.3, n))
    _compare(MujocoPlant(robot, A, **extra), PinocchioPlant(robot, A, **extra), rng, n)


@pytest.mark.parametrize("name", ROBOTS)
def test_mujoco_mass_matrix_is_pinocchio_plus_armature(name):
    robot = get_model(name)
    n = robot.dof
    arm = np.linspace(0.01, 0.1, n)
    plant = MujocoPlant(robot, np.ones(n), armature=arm)
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, n)
    np.testing.assert_allclose(
        plant.mass_matrix(q), robot.mass_matrix(q) + np.diag(arm), rtol=1e-9, atol=1e-12
    )


def test_motor_gear_is_the_input_scaling():
    robot = get_model("ur5")
    A = np.array([0.4, 0.7, 1.0, 1.2, 1.4, 1.6])
    plant = MujocoPlant(robot, A)
    np.testing.assert_array_equal(plant.mj_model.actuator_gear[:, 0], A)
    q = np.full(6, 0.3)
    qd = np.zeros(6)
    tau = np.linspace(-1.0, 1.0, 6)
    # q'' is affine in tau with slope D^-1 A: the gear scales the commanded torque
    da = plant.acceleration(0.0, q, qd, tau) - plant.acceleration(0.0, q, qd, 0 * tau)
    np.testing.assert_allclose(robot.mass_matrix(q) @ da, A * tau, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("friction", [False, True])
def test_two_link_mujoco_matches_analytic(friction):
    arm = TwoLinkPlanar.paper()
    A = [0.6, 0.6]
    fric = dict(viscous=[0.3, 0.2], armature=[0.1, 0.05]) if friction else {}
    truth = WithFriction(arm, **fric) if friction else arm
    rng = np.random.default_rng(2)
    _compare(MujocoPlant(arm, A, **fric), AnalyticPlant(truth, A), rng, 2)
    # at rest with no torque, MuJoCo's gravity is G(q) = [P4 c1 + P5 c12, P8 c12] (Eq. 25)
    plant = MujocoPlant(arm, A)
    q = np.array([0.4, -1.1])
    G = -arm.mass_matrix(q) @ plant.acceleration(0.0, q, np.zeros(2), np.zeros(2))
    P = arm.parameters
    np.testing.assert_allclose(
        G, [P[3] * np.cos(q[0]) + P[4] * np.cos(q.sum()), P[7] * np.cos(q.sum())], rtol=1e-10
    )


def test_mujoco_coulomb_friction_opposes_motion_and_is_bounded():
    """MuJoCo's frictionloss (a soft constraint, not the tanh law) dissipates and never exceeds
    F_c per joint."""
    robot = get_model("ur5")
    n = robot.dof
    Fc = np.linspace(0.5, 2.0, n)
    with_f = MujocoPlant(robot, np.ones(n), coulomb=Fc)
    without = MujocoPlant(robot, np.ones(n))
    rng = np.random.default_rng(9)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.normal(0, 1, n)
        tau = rng.normal(0, 5, n)
        f = robot.mass_matrix(q) @ (
            with_f.acceleration(0, q, qd, tau) - without.acceleration(0, q, qd, tau)
        )
        assert qd @ f < 0
        assert np.all(np.abs(f) <= Fc * (1 + 1e-6))


def test_mujoco_plant_rejects_nonfinite_trial_states():
    plant = MujocoPlant(get_model("double-pendulum"), [1.0, 1.0])
    assert np.all(np.isnan(plant.acceleration(0.0, [0.0, 0.0], [0.0, 0.0], [np.inf, 0.0])))
    assert np.all(np.isfinite(plant.acceleration(0.0, [0.0, 0.0], [0.0, 0.0], [1.0, 0.0])))


def test_mujoco_scenario_for_two_link_paper_arm_matches_analytic_run():
    raw = {
        "robot": {"model": "two-link-paper"},
        "plant": {"input_scaling": [0.6, 0.6]},
        "controller": {
            "K": 5.0,
            "gamma": 0.5,
            "initial_parameters": [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6],
        },
        "trajectory": {"q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
        "simulation": {"duration": 1.5, "output_dt": 0.01, "rtol": 1e-9, "atol": 1e-11},
    }
    ana = adaptarm.simulate(raw)
    raw["plant"]["engine"] = "mujoco"
    mj = adaptarm.simulate(raw)
    np.testing.assert_allclose(mj.q, ana.q, atol=1e-7)
    np.testing.assert_allclose(mj.P_hat, ana.P_hat, atol=1e-6)


# ---------------------------------------------------------------- Panda closed loop (slow)
PANDA_Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
PANDA_QF = [0.5, -0.4, -0.4, -1.9, 0.5, 1.2, 1.4]
TF, T = 1.5, 3.0


def _panda(engine, law):
    A = np.random.default_rng(2024).uniform(0.4, 1.6, 7)
    raw = {
        "robot": {"model": "panda"},
        "plant": {"engine": engine, "input_scaling": A.tolist(), "initial_q": PANDA_Q0},
        "controller": {
            "law": law,
            "K": [40.0, 40.0, 20.0, 20.0, 5.0, 5.0, 2.0],
            "filter": {"lambda": 10.0},
            "initial_parameter_scale": 0.5,
        },
        "trajectory": {"kind": "cubic", "q0": PANDA_Q0, "qf": PANDA_QF, "tf": TF},
        "simulation": {"duration": T, "output_dt": 0.01, "rtol": 1e-6, "atol": 1e-8},
    }
    if law == "adaptive":
        raw["controller"]["gamma"] = 2.0
    return adaptarm.simulate(raw)


@pytest.fixture(scope="module")
def panda_runs():
    return {
        "pinocchio": _panda("pinocchio", "adaptive"),
        "mujoco": _panda("mujoco", "adaptive"),
        "non-adaptive": _panda("pinocchio", "non-adaptive"),
    }


def _settled_error(res):
    """max |e_i| per joint after the move has settled (t >= t_f + 1 s)."""
    return np.abs(res.e[res.t >= TF + 1.0]).max(axis=0)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_panda_adaptive_tracks_with_unknown_gains(panda_runs, engine):
    res = panda_runs[engine]
    assert np.all((res.input_scaling >= 0.4) & (res.input_scaling <= 1.6))
    assert np.all(_settled_error(res) < 1e-3)
    assert np.all(np.abs(res.e[-1]) < 1e-3)


@pytest.mark.slow
def test_panda_engines_agree_and_non_adaptive_is_worse(panda_runs):
    pin_run, mj_run = panda_runs["pinocchio"], panda_runs["mujoco"]
    frozen = panda_runs["non-adaptive"]
    # two independent engines, one closed loop: same motion to integration accuracy
    np.testing.assert_allclose(mj_run.q, pin_run.q, atol=1e-5)
    worse = _settled_error(frozen).max()
    assert worse > 1e-3
    assert worse > 5 * _settled_error(pin_run).max()


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_plants_pickle_for_parallel_sweeps(engine):
    import pickle

    robot = get_model("double-pendulum")
    cls = PinocchioPlant if engine == "pinocchio" else MujocoPlant
    plant = cls(robot, [0.7, 1.3], viscous=[0.1, 0.2], armature=[0.01, 0.02])
    clone = pickle.loads(pickle.dumps(plant))
    args = (0.0, np.array([0.3, -0.2]), np.array([1.0, 0.5]), np.array([0.2, -0.1]))
    np.testing.assert_array_equal(clone.acceleration(*args), plant.acceleration(*args))
    np.testing.assert_array_equal(clone.input_scaling, plant.input_scaling)


def test_prismatic_joints_unlocked_panda_fingers():
    """With the fingers free the Panda has 9 joints, 2 prismatic (slide joints in MuJoCo); the
    second finger's <mimic> is kept as an independent joint, as the comparison needs."""
    from adaptarm.models import from_urdf
    from adaptarm.models.robots import urdf_path

    robot = from_urdf(urdf_path("panda"), mimic="independent")
    assert robot.dof == 9
    plant = MujocoPlant(robot, np.linspace(0.5, 1.5, 9), viscous=0.3, armature=0.01)
    assert [plant.mj_model.jnt_type[j] for j in (7, 8)] == [2, 2]  # mjJNT_SLIDE
    rng = np.random.default_rng(8)
    _compare(
        plant,
        PinocchioPlant(robot, np.linspace(0.5, 1.5, 9), viscous=0.3, armature=0.01),
        rng,
        9,
        k=5,
    )
    q, qd, qr_d, qr_dd = (rng.normal(size=9) for _ in range(4))
    rhs = robot.mass_matrix(q) @ qr_dd + robot.coriolis_matrix(q, qd) @ qr_d + robot.gravity(q)
    np.testing.assert_allclose(
        robot.regressor(q, qd, qr_d, qr_dd) @ robot.parameters,
        rhs,
        rtol=1e-9,
        atol=1e-9 * np.abs(rhs).max(),
    )


def test_time_varying_input_scaling_moves_the_gear():
    robot = get_model("double-pendulum")

    class Drifting(MujocoPlant):
        def input_scaling_at(self, t):
            return self.input_scaling * (1.0 + t)

    plant = Drifting(robot, [0.7, 1.3])
    args = (np.array([0.3, -0.2]), np.zeros(2))
    tau = np.array([0.2, -0.1])
    da = plant.acceleration(1.0, *args, tau) - plant.acceleration(1.0, *args, 0 * tau)
    np.testing.assert_allclose(
        robot.mass_matrix(args[0]) @ da, 2.0 * plant.input_scaling * tau, rtol=1e-9
    )
