"""Continuous (unbounded revolute) URDF joints: q keeps the joint angle, Pinocchio gets
(cos q, sin q). The regressor identity of Eqs. (5)-(7) and the plants against Pinocchio's own
algorithms at angles over several turns, MuJoCo's unlimited hinge, closed loops (sampled, the
real-time controller, a sweep), locked continuous joints, and multi-DoF joints refused."""

import copy
import os
import pickle

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import adaptarm  # noqa: E402
from adaptarm import cli  # noqa: E402
from adaptarm.errors import ModelError  # noqa: E402
from adaptarm.models import from_urdf, get_model  # noqa: E402
from adaptarm.models.robots import urdf_path  # noqa: E402
from adaptarm.plants.pinocchio import PinocchioPlant  # noqa: E402

TURNS = 10.0  # q drawn in [-10, 10] rad: more than three turns either way


def _link(name, mass, com, inertia):
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0.1 -0.2 0.3"/>'
        f'<mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="{ixy}" '
        f'ixz="{ixz}" iyz="{iyz}"/></inertial></link>'
    )


def _joint(name, kind, parent, child, xyz, rpy, axis):
    limit = (
        '<limit lower="-2" upper="2" effort="10" velocity="3"/>'
        if kind in ("revolute", "prismatic")
        else ""
    )
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>'
    )


#: A 4-joint arm: continuous about z, revolute about y, continuous about an unaligned axis,
#: prismatic; non-trivial inertias and placements everywhere.
ARM = "".join(
    [
        '<robot name="spinner"><link name="base"/>',
        _link("l1", 1.3, "0.01 0.02 0.1", (0.02, 0.03, 0.015, 0.001, -0.002, 0.0015)),
        _link("l2", 0.9, "0.15 -0.01 0.02", (0.004, 0.02, 0.021, -0.0008, 0.001, 0.0005)),
        _link("l3", 0.6, "0.05 0.03 -0.02", (0.003, 0.004, 0.005, 0.0002, -0.0003, 0.0001)),
        _link("l4", 0.3, "0.02 0.0 0.01", (0.001, 0.0012, 0.0009, 0.0, 0.0001, 0.0)),
        _joint("spin", "continuous", "base", "l1", "0 0 0.1", "0 0 0", "0 0 1"),
        _joint("shoulder", "revolute", "l1", "l2", "0.05 0 0.3", "0.3 0 0", "0 1 0"),
        _joint("roll", "continuous", "l2", "l3", "0.4 0 0", "0 0.2 0.1", "0 0.6 0.8"),
        _joint("slide", "prismatic", "l3", "l4", "0.1 0.05 0", "0 0 0.4", "1 0 0"),
        "</robot>",
    ]
)


@pytest.fixture(scope="module")
def arm_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("urdf") / "spinner.urdf"
    p.write_text(ARM)
    return str(p)


@pytest.fixture(scope="module")
def kinova_exact_path(tmp_path_factory):
    """The Kinova URDF with its rounded angles (3.14159265359, 1.57079632679) made exact."""
    text = open(urdf_path("kinova")).read()
    text = text.replace("3.14159265359", repr(np.pi)).replace("1.57079632679", repr(np.pi / 2))
    p = tmp_path_factory.mktemp("urdf") / "kinova_exact.urdf"
    p.write_text(text)
    return str(p)


def _configuration(m, q):
    """Pinocchio's own map from one coordinate per joint to its configuration vector."""
    return pin.integrate(m, pin.neutral(m), np.asarray(q, float))


def _pinocchio_terms(m, q, qd):
    d = m.createData()
    cfg = _configuration(m, q)
    M = pin.crba(m, d, cfg)
    M = np.triu(M) + np.triu(M, 1).T
    return (
        M,
        pin.computeCoriolisMatrix(m, d, cfg, qd).copy(),
        pin.computeGeneralizedGravity(m, d, cfg).copy(),
    )


def _states(n, k=12, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield (
            rng.uniform(-TURNS, TURNS, n),
            rng.normal(0, 2, n),
            rng.normal(0, 2, n),
            rng.normal(0, 5, n),
        )


def _worst_regressor_error(robot, k=12):
    worst = 0.0
    for q, qd, qr_d, qr_dd in _states(robot.dof, k):
        M, C, g = _pinocchio_terms(robot.pin_model, q, qd)
        rhs = M @ qr_dd + C @ qr_d + g
        lhs = robot.regressor(q, qd, qr_d, qr_dd) @ robot.parameters
        worst = max(worst, np.abs(lhs - rhs).max() / np.abs(rhs).max())
    return worst


# ------------------------------------------------------------------------------- the model
def test_continuous_joints_load_with_one_coordinate_each(arm_path):
    robot = from_urdf(arm_path)
    m = robot.pin_model
    kinds = [m.joints[j].shortname() for j in range(1, m.njoints)]
    assert kinds == [
        "JointModelRUBZ",
        "JointModelRY",
        "JointModelRevoluteUnboundedUnaligned",
        "JointModelPX",
    ]
    assert (m.nq, m.nv, robot.dof) == (6, 4, 4)
    assert robot.coordinates.continuous.tolist() == [0, 2]
    kinova = get_model("kinova")
    assert (kinova.pin_model.nq, kinova.dof) == (9, 6)
    assert kinova.coordinates.continuous.tolist() == [0, 3, 5]


@pytest.mark.parametrize("name", ["arm", "kinova"])
def test_coordinates_are_pinocchios_configuration(name, arm_path):
    robot = from_urdf(arm_path) if name == "arm" else get_model("kinova")
    m, coords = robot.pin_model, robot.coordinates
    for q, *_ in _states(robot.dof):
        cfg = coords(q)
        np.testing.assert_allclose(cfg, _configuration(m, q), rtol=0, atol=1e-15)
        back = coords.angles(cfg)  # continuous angles come back modulo 2 pi
        wrapped = np.angle(np.exp(1j * (back - q)))
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-12)
        fixed = np.setdiff1d(np.arange(robot.dof), coords.continuous)
        np.testing.assert_array_equal(back[fixed], q[fixed])
    assert get_model("panda").coordinates.identity  # no continuous joint: q is the configuration


@pytest.mark.parametrize("base", [True, False])
def test_mass_coriolis_gravity_are_pinocchios(arm_path, base):
    robot = from_urdf(arm_path, base_parameters=base)
    for q, qd, *_ in _states(robot.dof):
        M, C, g = _pinocchio_terms(robot.pin_model, q, qd)
        np.testing.assert_allclose(robot.mass_matrix(q), M, rtol=0, atol=1e-14 * np.abs(M).max())
        np.testing.assert_allclose(
            robot.coriolis_matrix(q, qd), C, rtol=0, atol=1e-14 * np.abs(C).max()
        )
        np.testing.assert_allclose(robot.gravity(q), g, rtol=0, atol=1e-14 * np.abs(g).max())
        np.testing.assert_allclose(
            robot.bias(q, qd), C @ qd + g, rtol=0, atol=1e-13 * np.abs(C @ qd + g).max()
        )


@pytest.mark.parametrize("base", [True, False])
def test_regressor_is_pinocchio_dynamics_over_several_turns(arm_path, kinova_exact_path, base):
    """Psi(q, q', q_r', q_r'') P = D q_r'' + C q_r' + G (Eq. 5) to 1e-12 relative, q in +-10 rad."""
    for path in (arm_path, kinova_exact_path):
        robot = from_urdf(path, base_parameters=base)
        assert _worst_regressor_error(robot) < 1e-12, path
        full = 0.0
        for q, qd, qr_d, qr_dd in _states(robot.dof, 5):
            M, C, g = _pinocchio_terms(robot.pin_model, q, qd)
            rhs = M @ qr_dd + C @ qr_d + g
            lhs = robot.full_regressor(q, qd, qr_d, qr_dd) @ robot.inertial_parameters
            full = max(full, np.abs(lhs - rhs).max() / np.abs(rhs).max())
        assert full < 1e-13


def test_continuous_double_pendulum_is_the_revolute_one():
    """example-robot-data's double pendulum with continuous joints: the same robot as the
    built-in revolute one, same parameters P, same Psi at any q (the angle is q itself)."""
    from adaptarm.models.robots import robots_directory

    path = os.path.join(
        robots_directory(), "double_pendulum_description/urdf/double_pendulum_continuous.urdf"
    )
    cont, rev = from_urdf(path), get_model("double-pendulum")
    assert cont.pin_model.nq == 4 and rev.pin_model.nq == 2
    assert cont.parameter_names == rev.parameter_names
    np.testing.assert_allclose(cont.parameters, rev.parameters, rtol=1e-12, atol=1e-15)
    for q, qd, qr_d, qr_dd in _states(2, 6):
        np.testing.assert_allclose(
            cont.regressor(q, qd, qr_d, qr_dd),
            rev.regressor(q, qd, qr_d, qr_dd),
            rtol=1e-12,
            atol=1e-13,
        )
        np.testing.assert_allclose(cont.mass_matrix(q), rev.mass_matrix(q), rtol=1e-13, atol=0)


def test_shipped_kinova_regressor_within_its_urdf_rounding():
    """The shipped URDF writes pi as 3.14159265359 (2e-12 off), so its 'zero' and 'dependent'
    columns are so only to about 1e-12; the base reduction drops that, nothing more (the same
    URDF with exact angles is exact to 1e-12, above, with the same 137 parameters)."""
    robot = get_model("kinova")
    assert robot.n_parameters == 137
    assert _worst_regressor_error(robot) < 1e-10


def test_dynamics_repeat_every_turn_of_a_continuous_joint(arm_path):
    robot = from_urdf(arm_path)
    shift = np.zeros(robot.dof)
    shift[robot.coordinates.continuous] = 2 * np.pi * np.array([3.0, -2.0])
    for q, qd, qr_d, qr_dd in _states(robot.dof, 5):
        a = robot.regressor(q, qd, qr_d, qr_dd)
        b = robot.regressor(q + shift, qd, qr_d, qr_dd)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.abs(a).max())
        half = q.copy()
        half[2] += np.pi  # half a turn is another pose
        assert np.abs(robot.gravity(half) - robot.gravity(q)).max() > 1e-3


def test_coriolis_property_2_skew_with_continuous_joints(arm_path):
    """D' - 2C is skew (Property 2), D' from a central difference along q' in q itself."""
    robot = from_urdf(arm_path)
    h = 1e-6
    for q, qd, *_ in _states(robot.dof, 5):
        Md = (robot.mass_matrix(q + h * qd) - robot.mass_matrix(q - h * qd)) / (2 * h)
        N = Md - 2 * robot.coriolis_matrix(q, qd)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * np.abs(Md).max())


# ------------------------------------------------------------------------------- the plants
@pytest.mark.parametrize("name", ["arm", "kinova"])
def test_pinocchio_and_mujoco_plants_agree_over_several_turns(name, arm_path):
    pytest.importorskip("mujoco")
    from adaptarm.plants.mujoco import MujocoPlant

    robot = from_urdf(arm_path) if name == "arm" else get_model("kinova")
    n = robot.dof
    rng = np.random.default_rng(11)
    A = rng.uniform(0.4, 1.6, n)
    extra = dict(viscous=rng.uniform(0.0, 1.0, n), armature=rng.uniform(0.0, 0.1, n))
    pp, mp = PinocchioPlant(robot, A, **extra), MujocoPlant(robot, A, **extra)
    assert mp.mj_model.jnt_limited.tolist() == [False] * n
    m = robot.pin_model
    for q, qd, tau, _ in _states(n):
        a_pin = pp.acceleration(0.0, q, qd, tau)
        a_mj = mp.acceleration(0.0, q, qd, tau)
        np.testing.assert_allclose(a_mj, a_pin, rtol=0, atol=1e-10 * np.abs(a_pin).max())
        # and Pinocchio's ABA is the dynamics of Eq. (4) with friction and armature
        M, C, g = _pinocchio_terms(m, q, qd)
        lhs = (M + np.diag(extra["armature"])) @ a_pin + C @ qd + g
        rhs = A * tau - extra["viscous"] * qd
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10 * np.abs(rhs).max())
        np.testing.assert_allclose(
            mp.mass_matrix(q), M + np.diag(extra["armature"]), rtol=0, atol=1e-12 * np.abs(M).max()
        )


def test_models_and_plants_pickle(arm_path):
    robot = from_urdf(arm_path)
    again = pickle.loads(pickle.dumps(robot))
    assert again.coordinates.continuous.tolist() == [0, 2]
    plant = pickle.loads(pickle.dumps(PinocchioPlant(robot, np.ones(4))))
    q = np.array([7.0, 0.3, -9.0, 0.05])
    np.testing.assert_array_equal(
        plant.acceleration(0.0, q, np.ones(4), np.ones(4)),
        PinocchioPlant(robot, np.ones(4)).acceleration(0.0, q, np.ones(4), np.ones(4)),
    )


# ------------------------------------------------------------------------------ closed loops
def _arm_scenario(path, engine="pinocchio", **sim):
    return {
        "robot": {"urdf": path},
        "plant": {
            "engine": engine,
            "input_scaling": [0.6, 1.4, 0.8, 1.2],
            "armature": [0.02, 0.02, 0.01, 0.01],
        },
        "controller": {
            "K": [5.0, 5.0, 1.0, 1.0],
            "gamma": 2.0,
            "initial_parameter_scale": 0.5,
            "filter": {"lambda": 10.0},
        },
        # both continuous joints turn further than a full turn
        "trajectory": {
            "kind": "cubic",
            "q0": [0.0, 0.2, 0.0, 0.0],
            "qf": [7.5, -0.3, -8.0, 0.05],
            "tf": 1.5,
        },
        "simulation": {
            "duration": 2.5,
            "output_dt": 0.01,
            "mode": "sampled",
            "rate_hz": 1000.0,
            "substeps": 1,
            **sim,
        },
    }


def test_sampled_closed_loop_tracks_through_several_turns_on_both_plants(arm_path):
    pytest.importorskip("mujoco")
    res = adaptarm.simulate(_arm_scenario(arm_path))
    assert np.abs(res.q[-1] - [7.5, -0.3, -8.0, 0.05]).max() < 1e-3  # no wrapping of q
    assert np.abs(res.e[-1]).max() < 1e-3
    mj = adaptarm.simulate(_arm_scenario(arm_path, engine="mujoco"))
    np.testing.assert_allclose(mj.q, res.q, rtol=0, atol=1e-9)
    off = _arm_scenario(arm_path)
    off["controller"]["law"] = "non-adaptive"
    del off["controller"]["gamma"]
    assert np.abs(adaptarm.simulate(off).e[-1]).max() > 10 * np.abs(res.e[-1]).max()


def test_realtime_controller_drives_a_continuous_joint_robot(arm_path):
    """adaptarm.realtime.Controller in a user's loop is the sampled engine's controller."""
    from adaptarm.realtime import Controller
    from adaptarm.simulation.sampled import rk4_hold

    scenario = _arm_scenario(arm_path, duration=1.0, output_dt=1e-3)
    res = adaptarm.simulate(scenario)
    ctrl = Controller.from_scenario(scenario)
    scn = adaptarm.load_scenario(scenario)
    plant = adaptarm.scenario.build_plant(scn, scn.model())
    y = np.r_[scenario["trajectory"]["q0"], np.zeros(4)]
    h = 1e-3
    taus = []
    for k in range(res.t.size):
        tau = ctrl.step(k * h, y[:4], y[4:])
        taus.append(tau)
        y = rk4_hold(plant, k * h, (k + 1) * h, y, tau, 1)
    np.testing.assert_allclose(np.array(taus), res.tau, rtol=0, atol=1e-9 * np.abs(res.tau).max())


def test_continuous_mode_tracks_through_several_turns(arm_path):
    cont = _arm_scenario(arm_path, mode="continuous", rtol=1e-7, atol=1e-9)
    for key in ("rate_hz", "substeps"):
        del cont["simulation"][key]
    res = adaptarm.simulate(cont)
    assert np.abs(res.e[-1]).max() < 1e-3


def test_a_sweep_runs_on_continuous_joints(arm_path, tmp_path):
    from adaptarm.backends import LocalBackend
    from adaptarm.sweep import load_sweep, run_sweep

    pq = pytest.importorskip("pyarrow.parquet")
    spec = load_sweep(
        {
            "scenario": _arm_scenario(arm_path, duration=1.0),
            "runs": 2,
            "seed": 1,
            "chunk_size": 1,
            "vary": {"plant.input_scaling": {"uniform": [0.5, 1.5]}},
        }
    )
    out = run_sweep(spec, tmp_path / "sweep", backend=LocalBackend(1), progress=False, plots=False)
    assert (out.ran, out.failed) == (2, 0)
    table = pq.read_table(tmp_path / "sweep" / "runs.parquet")
    assert table["status"].to_pylist() == ["ok", "ok"]


def test_kinova_example_tracks():
    path = os.path.join(os.path.dirname(__file__), os.pardir, "examples", "kinova.toml")
    scn = adaptarm.load_scenario(path)
    assert scn["simulation"]["mode"] == "sampled"
    res = adaptarm.simulate(scn)
    assert np.abs(res.q[-1, 5] - 7.5) < 1e-4  # the continuous wrist turned beyond 2 pi
    assert np.all(np.abs(res.e[-1]) < 1e-4)
    d = copy.deepcopy(scn.to_dict())
    d["controller"]["law"] = "non-adaptive"
    del d["controller"]["gamma"]
    assert np.abs(adaptarm.simulate(d).e[-1]).max() > 100 * np.abs(res.e[-1]).max()


# ---------------------------------------------------------------------------- locked joints
@pytest.mark.parametrize("angle", [None, 1.1, 1.1 + 4 * np.pi, -2.5])
def test_locked_continuous_joint_is_the_full_robot_held_at_its_angle(arm_path, angle):
    """Locking 'roll' at angle a gives the full robot's D, C, G on the other joints at
    q_roll = a, q_roll' = 0 (and the regressor identity on the reduced robot)."""
    locked = ["roll"] if angle is None else {"roll": angle}
    robot = from_urdf(arm_path, locked_joints=locked)
    full = from_urdf(arm_path)
    assert robot.dof == 3 and robot.joint_names == ("spin", "shoulder", "slide")
    assert robot.coordinates.continuous.tolist() == [0]
    free = [0, 1, 3]
    a = 0.0 if angle is None else angle
    for q, qd, qr_d, qr_dd in _states(3, 6):
        qf, qdf = np.insert(q, 2, a), np.insert(qd, 2, 0.0)
        M, C, g = _pinocchio_terms(full.pin_model, qf, qdf)
        ix = np.ix_(free, free)
        np.testing.assert_allclose(robot.mass_matrix(q), M[ix], rtol=0, atol=1e-14)
        np.testing.assert_allclose(
            robot.coriolis_matrix(q, qd), C[ix], rtol=0, atol=1e-13 * np.abs(C).max()
        )
        np.testing.assert_allclose(robot.gravity(q), g[free], rtol=0, atol=1e-13 * np.abs(g).max())
        lhs = robot.regressor(q, qd, qr_d, qr_dd) @ robot.parameters
        rhs = M[ix] @ qr_dd + C[ix] @ qr_d + g[free]
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max())
    if angle is not None:
        assert robot.locked_positions == {"roll": float(angle)}
        assert pickle.loads(pickle.dumps(robot)).locked_positions == {"roll": float(angle)}


def test_kinova_with_its_wrist_locked_at_an_angle():
    wrist = "j2s6s200_joint_6"
    robot = from_urdf(urdf_path("kinova"), locked_joints={wrist: 0.7})
    other = from_urdf(urdf_path("kinova"), locked_joints=[(wrist, 0.7 + 2 * np.pi)])
    neutral = from_urdf(urdf_path("kinova"), locked_joints=[wrist])
    assert robot.dof == 5 and robot.coordinates.continuous.tolist() == [0, 3]
    q = np.array([5.0, 2.5, 3.0, -7.0, 2.0])
    np.testing.assert_allclose(other.mass_matrix(q), robot.mass_matrix(q), rtol=0, atol=1e-14)
    assert np.abs(neutral.mass_matrix(q) - robot.mass_matrix(q)).max() > 1e-5


@pytest.mark.parametrize(
    "locked, match",
    [
        ({"roll": float("nan")}, "position must be a finite number"),
        ({"roll": "half"}, "position must be a finite number"),
        ([("roll", 1.0, 2.0)], "give a name or a"),
        ({"elbow": 1.0}, "locked joint 'elbow' is not a joint"),
    ],
)
def test_bad_locked_positions_one_line_errors(arm_path, locked, match):
    with pytest.raises(ModelError, match=match) as exc:
        from_urdf(arm_path, locked_joints=locked)
    assert "\n" not in str(exc.value)


def test_scenario_locks_a_continuous_joint_at_an_angle(arm_path, tmp_path):
    from adaptarm.errors import ScenarioError

    toml = tmp_path / "s.toml"
    toml.write_text(
        f'[robot]\nurdf = "{arm_path}"\nlocked_joints = {{ roll = 1.1 }}\n'
        "[controller]\nK = 1.0\n[trajectory]\nqf = [7.0, 0.2, 0.01]\ntf = 1.0\n"
    )
    scn = adaptarm.load_scenario(toml)
    assert scn["robot"]["locked_joints"] == {"roll": 1.1}
    assert scn.model() is from_urdf(arm_path, locked_joints={"roll": 1.1})
    assert adaptarm.load_scenario(scn.to_dict()).to_dict() == scn.to_dict()
    for bad, match in [
        ({"roll": "x"}, r"robot.locked_joints.roll: must be a number"),
        ({"elbow": 0.0}, r"robot.locked_joints: locked joint 'elbow'"),
    ]:
        d = scn.to_dict()
        d["robot"]["locked_joints"] = bad
        with pytest.raises(ScenarioError, match=match):
            adaptarm.load_scenario(d)


# --------------------------------------------------------------------------- multi-DoF joints
def _multi(kind):
    axis = "0 0 1"
    return "".join(
        [
            '<robot name="mover"><link name="world"/>',
            _link("body", 2.0, "0 0 0", (0.1, 0.1, 0.1, 0, 0, 0)),
            _link("arm", 0.5, "0.1 0 0", (0.01, 0.01, 0.01, 0, 0, 0)),
            _joint("carrier", kind, "world", "body", "0 0 0", "0 0 0", axis),
            _joint("wheel", "continuous", "body", "arm", "0.2 0 0", "0 0 0", "0 0 1"),
            "</robot>",
        ]
    )


@pytest.mark.parametrize(
    "kind, shortname", [("floating", "JointModelFreeFlyer"), ("planar", "JointModelPlanar")]
)
def test_multi_dof_joints_are_a_clear_error(tmp_path, kind, shortname):
    p = tmp_path / f"{kind}.urdf"
    p.write_text(_multi(kind))
    with pytest.raises(ModelError) as exc:
        from_urdf(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert f"carrier ({shortname})" in msg and "only 1-DoF revolute, continuous or prismatic" in msg
    assert "wheel" not in msg  # the continuous joint is fine
    locked = from_urdf(p, locked_joints=["carrier"])  # locked at its neutral pose: fine
    assert locked.dof == 1 and locked.coordinates.continuous.tolist() == [0]
    with pytest.raises(ModelError, match="several coordinates"):
        from_urdf(p, locked_joints={"carrier": 0.5})


def test_cli_multi_dof_joint_exit_2_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "robot.urdf").write_text(_multi("planar"))
    toml = tmp_path / "s.toml"
    toml.write_text(
        '[robot]\nurdf = "robot.urdf"\n[controller]\nK = 1.0\n[trajectory]\nqf = [0.1]\ntf = 1.0\n'
    )
    monkeypatch.setattr(cli, "COMMANDS", ["run", "robots"])
    status = cli.main(["run", str(toml), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "JointModelPlanar" in err
    assert not (tmp_path / "out").exists()
