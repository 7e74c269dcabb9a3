"""Compiled URDF kernels (adaptarm.models.urdf_kernels) against Pinocchio, the ground truth:
D, C, G, Psi (and Psi P), C q' + G and forward dynamics at random states, on every built-in
robot and on example-robot-data URDFs that are not built-ins (trees, prismatic and unaligned
joints, locked joints)."""

import os
import zlib

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from adaptarm.errors import ModelError  # noqa: E402
from adaptarm.models import from_urdf, get_model  # noqa: E402
from adaptarm.models import urdf_kernels as K  # noqa: E402
from adaptarm.models.robots import BUILTIN_ROBOTS, robots_directory  # noqa: E402
from adaptarm.plants.dynamics import urdf_acceleration_jit  # noqa: E402
from adaptarm.plants.pinocchio import PinocchioPlant  # noqa: E402

#: URDFs of example-robot-data that are not built-ins: (path below robots/, locked joints)
OTHER_ROBOTS = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", ()),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", ()),
    "so100": ("so_arm_description/urdf/so100.urdf", ()),
    "talos-left-arm": ("talos_data/robots/talos_left_arm.urdf", ("gripper_left_joint",)),
    # a tree of four fingers, one joint about an unaligned axis
    "allegro": ("allegro_hand_description/urdf/allegro_left_hand.urdf", ()),
    # two arms on one torso (a tree), the left gripper's prismatic fingers kept
    "baxter": (
        "baxter_description/urdf/baxter.urdf",
        ("head_pan", "r_gripper_l_finger_joint", "r_gripper_r_finger_joint"),
    ),
    # the Panda with its prismatic fingers free
    "panda-fingers": ("panda_description/urdf/panda.urdf", ()),
}
ROBOTS = sorted(BUILTIN_ROBOTS) + sorted(OTHER_ROBOTS)
#: the largest models take several seconds to reduce to base parameters (twice in the first test)
SLOW = ("baxter", "panda-fingers")
ROBOT_PARAMS = [pytest.param(r, marks=pytest.mark.slow) if r in SLOW else r for r in ROBOTS]
TOL = 1e-12


def _robot(name):
    if name in BUILTIN_ROBOTS:
        return get_model(name)
    rel, locked = OTHER_ROBOTS[name]
    # the fingers' <mimic> kept as independent joints: the dynamics are compared joint by joint
    return from_urdf(
        os.path.join(robots_directory(), rel), locked_joints=locked, mimic="independent"
    )


def _rel(x, ref):
    return np.abs(np.asarray(x) - ref).max() / max(np.abs(ref).max(), 1e-300)


def _states(robot, k=3, seed=None):
    rng = np.random.default_rng(seed if seed is not None else zlib.crc32(robot.name.encode()))
    n = robot.dof
    for _ in range(k):
        # angles beyond +-pi too (continuous joints are unbounded)
        yield (
            rng.uniform(-4.0, 4.0, n),
            rng.normal(0, 2, n),
            rng.normal(0, 2, n),
            rng.normal(0, 5, n),
        )


@pytest.mark.parametrize("name", ROBOT_PARAMS)
def test_kernels_match_pinocchio(name):
    robot = _robot(name)
    arrays = K.kernel_arrays(robot)
    n, p = robot.dof, robot.parameters.size
    m = robot.pin_model
    d = m.createData()
    D, C = np.full((n, n), np.nan), np.full((n, n), np.nan)
    G, h, entries = np.full(n, np.nan), np.full(n, np.nan), np.full(p, np.nan)
    Psi, Y = np.full((n, p), np.nan), np.full((n, 10 * n), np.nan)
    # every column each row sees (base_parameters=False): P is the inertial parameters exactly
    full = from_urdf(
        robot.source, locked_joints=robot._locked_spec(), base_parameters=False, mimic=robot.mimic
    )
    full_arrays = K.kernel_arrays(full)
    Psi_full = np.full((n, full.parameters.size), np.nan)
    for q, qd, qr_d, qr_dd in _states(robot):
        cfg = robot.coordinates(q)
        M = pin.crba(m, d, cfg)
        M = np.triu(M) + np.triu(M, 1).T
        Cp = pin.computeCoriolisMatrix(m, d, cfg, qd).copy()
        Gp = pin.computeGeneralizedGravity(m, d, cfg).copy()
        K.mass_matrix(q, arrays, D)
        K.coriolis_matrix(q, qd, arrays, C)
        K.gravity(q, arrays, G)
        K.bias(q, qd, arrays, h)
        K.regressor(q, qd, qr_d, qr_dd, arrays, Psi)
        K.regressor_entries(q, qd, qr_d, qr_dd, arrays, entries)
        assert _rel(D, M) < TOL
        assert _rel(C, Cp) < TOL
        assert _rel(G, Gp) < TOL
        assert _rel(h, pin.nonLinearEffects(m, d, cfg, qd)) < TOL
        # Eq. (5): Psi P = D qr'' + C(q, q') qr' + G, with Pinocchio's D, C, G. Exact for the
        # full regressor and the inertial parameters; the rows' blocks carry the model's own
        # rounding (~5e-12 on the Kinova, whose URDF writes pi to 12 digits, so some columns
        # are ~1e-11 instead of 0): there the kernel must equal UrdfRobot.regressor
        rhs = M @ qr_dd + Cp @ qr_d + Gp
        K.full_regressor(q, qd, qr_d, qr_dd, arrays, Y)
        assert _rel(Y @ robot.inertial_parameters, rhs) < TOL
        K.regressor(q, qd, qr_d, qr_dd, full_arrays, Psi_full)
        assert _rel(Psi_full, full.regressor(q, qd, qr_d, qr_dd)) < TOL
        assert _rel(Psi_full @ full.parameters, rhs) < 1e-10
        assert _rel(Psi @ robot.parameters, rhs) < 1e-10
        Psi_model = robot.regressor(q, qd, qr_d, qr_dd)
        assert _rel(Psi, Psi_model) < TOL
        assert _rel(Psi @ robot.parameters, Psi_model @ robot.parameters) < TOL
        assert np.array_equal(entries, Psi[arrays.psi_rows, np.arange(p)])


@pytest.mark.parametrize("name", ROBOTS)
def test_forward_dynamics_match_pinocchio_aba(name):
    robot = _robot(name)
    arrays = K.kernel_arrays(robot)
    n = robot.dof
    rng = np.random.default_rng(7)
    a, viscous, coulomb = rng.uniform(0.5, 1.5, n), rng.uniform(0, 1, n), rng.uniform(0, 2, n)
    armature = rng.uniform(0.0, 0.05, n)
    plant = PinocchioPlant(robot, a, viscous=viscous, coulomb=coulomb, armature=armature)
    m = pin.Model(robot.pin_model)
    m.armature = armature
    d = m.createData()
    out = np.full(n, np.nan)
    cols = np.arange(3 * n).reshape(n, 3)
    only_armature = np.column_stack((armature, np.zeros(n), np.zeros(n))).ravel()
    pa = plant.arrays()  # [I_a, F_v, F_c] per joint, the compiled loop's plant
    eps = plant.coulomb_smoothing
    for q, qd, _, _ in _states(robot):
        u = rng.normal(0, 5, n)
        assert urdf_acceleration_jit(q, qd, u, True, only_armature, cols, eps, arrays, out)
        assert _rel(out, pin.aba(m, d, robot.coordinates(q), qd, u)) < TOL
        assert urdf_acceleration_jit(q, qd, u, False, pa.fric_P, cols, eps, arrays, out)
        assert (
            _rel(
                out,
                pin.aba(robot.pin_model, robot.pin_model.createData(), robot.coordinates(q), qd, u),
            )
            < TOL
        )
        tau = rng.normal(0, 5, n)
        assert urdf_acceleration_jit(
            q, qd, a * tau, True, pa.fric_P, pa.fric_cols, eps, arrays, out
        )
        assert _rel(out, plant.acceleration(0.0, q, qd, tau)) < TOL


def test_continuous_joint_angle_is_periodic():
    robot = get_model("kinova")
    arrays = K.kernel_arrays(robot)
    rng = np.random.default_rng(3)
    q, qd, qr_d, qr_dd = (rng.normal(0, 1, robot.dof) for _ in range(4))
    shifted = q.copy()
    shifted[robot.coordinates.continuous] += 2 * np.pi
    P1, P2 = (np.empty((robot.dof, robot.parameters.size)) for _ in range(2))
    K.regressor(q, qd, qr_d, qr_dd, arrays, P1)
    K.regressor(shifted, qd, qr_d, qr_dd, arrays, P2)
    assert _rel(P2, P1) < 1e-12


def test_arrays_are_packed_once_and_private_copies_have_own_buffers():
    robot = get_model("ur5")
    a = K.kernel_arrays(robot)
    assert K.kernel_arrays(robot) is a
    b = K.kernel_arrays(robot, private=True)
    assert b.parent is a.parent and b.Y is not a.Y
    with pytest.raises(ValueError):
        a.mass[0] = 1.0  # the model part is read-only
    assert a.psi_rows.size == robot.parameters.size


def test_kernel_arrays_reject_an_analytic_model():
    with pytest.raises(ModelError, match="URDF kernels need a URDF robot"):
        K.kernel_arrays(get_model("two-link-paper"))


def test_robot_method_delegates_to_the_packed_arrays():
    robot = get_model("double-pendulum")
    assert robot.kernel_arrays() is K.kernel_arrays(robot)
