"""URDF robots through Pinocchio: the row-decoupled Slotine-Li regressor against Pinocchio's own
dynamics, the base-parameter reduction, Property 2, built-ins, scenarios and bad input."""

import copy
import os
import pickle

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import adaptarm  # noqa: E402
from adaptarm import cli  # noqa: E402
from adaptarm.errors import ModelError, ScenarioError  # noqa: E402
from adaptarm.models import available_models, from_urdf, get_model  # noqa: E402
from adaptarm.models.robots import BUILTIN_ROBOTS, urdf_path  # noqa: E402

ROBOTS = sorted(BUILTIN_ROBOTS)


def _states(rng, n, k=15):
    for _ in range(k):
        yield (
            rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 2, n),
            rng.normal(0, 2, n),
            rng.normal(0, 5, n),
        )


def _pinocchio_dynamics(robot, q, qd, qr_d, qr_dd):
    """M(q) qr'' + C(q, q') qr' + g(q) straight from Pinocchio's algorithms.

    q holds one coordinate per joint; Pinocchio's own ``integrate`` from the neutral
    configuration turns it into a configuration vector ((cos, sin) for a continuous joint).
    """
    m = robot.pin_model
    d = m.createData()
    q = pin.integrate(m, pin.neutral(m), np.asarray(q, float))
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(m, d, q, qd)
    g = pin.computeGeneralizedGravity(m, d, q)
    return M @ qr_dd + C @ qr_d + g


def test_builtins_are_listed_with_expected_joint_counts():
    names = available_models()
    for name in ("panda", "ur5", "double-pendulum"):
        assert name in names
    assert get_model("panda").dof == 7  # fingers locked
    assert get_model("panda").locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert get_model("ur5").dof == 6
    assert get_model("double-pendulum").dof == 2


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("base", [True, False])
def test_regressor_times_parameters_is_pinocchio_dynamics(name, base):
    robot = (
        get_model(name)
        if base
        else from_urdf(
            urdf_path(name), locked_joints=BUILTIN_ROBOTS[name][1], base_parameters=False
        )
    )
    rng = np.random.default_rng(7)
    for q, qd, qr_d, qr_dd in _states(rng, robot.dof):
        lhs = robot.regressor(q, qd, qr_d, qr_dd) @ robot.parameters
        rhs = _pinocchio_dynamics(robot, q, qd, qr_d, qr_dd)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.abs(rhs).max())


@pytest.mark.parametrize("name", ROBOTS)
def test_rows_see_only_their_own_block(name):
    robot = get_model(name)
    rng = np.random.default_rng(3)
    assert robot.blocks[0].start == 0 and robot.blocks[-1].stop == robot.n_parameters
    for a, b in zip(robot.blocks[:-1], robot.blocks[1:], strict=True):
        assert a.stop == b.start
    for q, qd, qr_d, qr_dd in _states(rng, robot.dof, k=5):
        Psi = robot.regressor(q, qd, qr_d, qr_dd)
        for i, blk in enumerate(robot.blocks):
            outside = np.delete(Psi[i], np.arange(blk.start, blk.stop))
            assert np.all(outside == 0.0)
            assert np.any(Psi[i, blk] != 0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_base_parameters_lose_nothing_and_are_independent(name):
    locked = BUILTIN_ROBOTS[name][1]
    full = from_urdf(urdf_path(name), locked_joints=locked, base_parameters=False)
    base = from_urdf(urdf_path(name), locked_joints=locked, base_parameters=True)
    assert base.n_parameters < full.n_parameters
    rng = np.random.default_rng(11)  # not the seed used to find the base parameters
    W = []
    for q, qd, qr_d, qr_dd in _states(rng, base.dof, k=30):
        Psi_b = base.regressor(q, qd, qr_d, qr_dd)
        Psi_f = full.regressor(q, qd, qr_d, qr_dd)
        scale = np.abs(Psi_f @ full.parameters).max()
        np.testing.assert_allclose(
            Psi_b @ base.parameters, Psi_f @ full.parameters, rtol=0, atol=1e-10 * scale
        )
        W.append(Psi_b)
    # every row's base columns are linearly independent over states: full column rank per block
    W = np.array(W)
    for i, blk in enumerate(base.blocks):
        Wi = W[:, i, blk]
        if Wi.shape[0] >= Wi.shape[1]:
            assert np.linalg.matrix_rank(Wi) == Wi.shape[1]


def test_base_parameter_reduction_is_reproducible():
    path = urdf_path("ur5")
    a = from_urdf(path, base_parameters=True)
    from adaptarm.models.urdf import UrdfRobot

    b = UrdfRobot(a.pin_model, source=a.source)  # rebuilt, not the cached object
    assert a.parameter_names == b.parameter_names
    np.testing.assert_array_equal(a.parameters, b.parameters)


@pytest.mark.parametrize("name", ROBOTS)
def test_coriolis_property_2_skew(name):
    """D' - 2C is skew-symmetric; D' by central differences along q'."""
    robot = get_model(name)
    rng = np.random.default_rng(5)
    h = 1e-6
    for q, qd, _, _ in _states(rng, robot.dof, k=5):
        Dd = (robot.mass_matrix(q + h * qd) - robot.mass_matrix(q - h * qd)) / (2 * h)
        N = Dd - 2 * robot.coriolis_matrix(q, qd)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6 * np.abs(Dd).max())


@pytest.mark.parametrize("name", ROBOTS)
def test_mass_matrix_symmetric_positive_definite(name):
    robot = get_model(name)
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, robot.dof)
    D = robot.mass_matrix(q)
    np.testing.assert_array_equal(D, D.T)
    assert np.linalg.eigvalsh(D).min() > 0


def test_locked_fingers_merge_into_hand():
    path = urdf_path("panda")
    free = pin.buildModelFromUrdf(path)
    robot = get_model("panda")
    mass = lambda m: sum(m.inertias[j].mass for j in range(1, m.njoints))  # noqa: E731
    assert free.nv == 9 and robot.dof == 7
    assert mass(robot.pin_model) == pytest.approx(mass(free), rel=1e-12)


def test_model_is_cached_and_pickles():
    path = urdf_path("double-pendulum")
    assert from_urdf(path) is from_urdf(path)
    assert get_model("panda") is get_model("panda")
    robot = get_model("double-pendulum")
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.name == "double-pendulum" and clone.dof == 2
    np.testing.assert_array_equal(clone.parameters, robot.parameters)


# ------------------------------------------------------------------------------ bad URDFs
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


FIXED_ONLY = """<robot name="bolted"><link name="a"/><link name="b"/>
<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"""


def test_missing_urdf(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        from_urdf(tmp_path / "nope.urdf")


def test_malformed_urdf_one_line_error(tmp_path, capfd):
    p = _write(tmp_path, "bad.urdf", "<robot name='x'><link name='a'>")
    with pytest.raises(ModelError, match="not a valid URDF") as exc:
        from_urdf(p)
    assert "\n" not in str(exc.value)
    assert capfd.readouterr().err == ""  # urdfdom's own messages are captured, not printed


def test_urdf_without_movable_joints(tmp_path):
    p = _write(tmp_path, "fixed.urdf", FIXED_ONLY)
    with pytest.raises(ModelError, match="no movable joints"):
        from_urdf(p)


def test_unknown_locked_joint():
    with pytest.raises(ModelError, match="locked joint 'panda_joint9' is not a joint"):
        from_urdf(urdf_path("panda"), locked_joints=["panda_joint9"])


def test_locking_every_joint_leaves_nothing():
    with pytest.raises(ModelError, match="no movable joints left"):
        from_urdf(urdf_path("double-pendulum"), locked_joints=["joint1", "joint2"])


# ----------------------------------------------------------------------------- scenarios
def _scenario(robot, **plant):
    n = 2
    return {
        "robot": robot,
        "plant": {"input_scaling": [0.6, 1.4], **plant},
        "controller": {"K": 0.5, "gamma": 1.0, "initial_parameter_scale": 0.5},
        "trajectory": {"q0": [0.0] * n, "qf": [0.5, -0.5], "tf": 1.0},
        "simulation": {"duration": 1.0, "output_dt": 0.05, "rtol": 1e-6, "atol": 1e-8},
    }


def test_scenario_urdf_relative_to_file(tmp_path):
    import shutil

    shutil.copy(urdf_path("double-pendulum"), tmp_path / "dp.urdf")
    toml = tmp_path / "s.toml"
    toml.write_text(
        '[robot]\nurdf = "dp.urdf"\n[controller]\nK = 1.0\n'
        "[trajectory]\nqf = [0.1, 0.2]\ntf = 1.0\n"
    )
    scn = adaptarm.load_scenario(toml)
    assert scn["robot"]["urdf"] == os.path.normpath(tmp_path / "dp.urdf")
    assert scn["robot"]["base_parameters"] is True
    assert scn["plant"]["engine"] == "pinocchio"  # the default for URDF robots
    assert scn.model().dof == 2


def test_scenario_initial_parameter_scale_and_zeros():
    scn = adaptarm.load_scenario(_scenario({"model": "double-pendulum"}))
    objs = adaptarm.scenario.build(scn)
    np.testing.assert_allclose(objs.controller.P_hat0, 0.5 * objs.model.parameters)
    raw = _scenario({"model": "double-pendulum"})
    raw["controller"].pop("initial_parameter_scale")
    raw["controller"]["initial_parameters"] = "zeros"
    objs = adaptarm.scenario.build(adaptarm.load_scenario(raw))
    np.testing.assert_array_equal(objs.controller.P_hat0, 0.0)


@pytest.mark.parametrize(
    "mutate, key",
    [
        (lambda d: d["robot"].update(urdf="x.urdf"), "robot.urdf"),
        (lambda d: d["robot"].update(locked_joints=["joint1"]), "robot.locked_joints"),
        (lambda d: d["plant"].update(engine="analytic"), "plant.engine"),
        (lambda d: d["plant"].update(engine="bullet"), "plant.engine"),
        (lambda d: d["plant"].update(viscous=[0.1, -1.0]), "plant.viscous[1]"),
        (lambda d: d["plant"].update(armature=[0.1]), "plant.armature"),
        (
            lambda d: (
                d["controller"].update(initial_parameters="ones", initial_parameter_scale=None)
                or d["controller"].pop("initial_parameter_scale")
            ),
            "controller.initial_parameters",
        ),
        (
            lambda d: d["controller"].update(initial_parameters=[0.0]),
            "controller.initial_parameter_scale",
        ),
        (lambda d: d["controller"].update(friction="yes"), "controller.friction"),
    ],
)
def test_scenario_errors_name_the_key(mutate, key):
    raw = _scenario({"model": "double-pendulum"})
    mutate(raw)
    with pytest.raises(ScenarioError) as exc:
        adaptarm.load_scenario(raw)
    assert str(exc.value).startswith(key)
    assert "\n" not in str(exc.value)


def test_pinocchio_engine_rejects_analytic_model():
    raw = _scenario({"model": "two-link-paper"}, engine="pinocchio")
    with pytest.raises(ScenarioError, match="plant.engine"):
        adaptarm.load_scenario(raw)


@pytest.mark.parametrize(
    "urdf_text, locked, needle",
    [
        (None, [], "not found"),
        ("<robot name='x'><link name='a'>", [], "not a valid URDF"),
        (FIXED_ONLY, [], "no movable joints"),
        ("DP", ["elbow"], "locked joint 'elbow'"),
    ],
)
def test_cli_bad_urdf_exit_2_one_line(tmp_path, capsys, monkeypatch, urdf_text, locked, needle):
    urdf = tmp_path / "robot.urdf"
    if urdf_text == "DP":
        urdf.write_text(open(urdf_path("double-pendulum")).read())
    elif urdf_text is not None:
        urdf.write_text(urdf_text)
    toml = tmp_path / "s.toml"
    toml.write_text(
        f'[robot]\nurdf = "robot.urdf"\nlocked_joints = {locked!r}\n'
        "[controller]\nK = 1.0\n[trajectory]\nqf = [0.1, 0.2]\ntf = 1.0\n".replace("'", '"')
    )
    monkeypatch.setattr(cli, "COMMANDS", ["run", "robots"])
    status = cli.main(["run", str(toml), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and needle in err and err.startswith("adaptarm: error: robot.")
    assert not (tmp_path / "out").exists()


def test_cli_robots_lists_builtins(capsys, monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ["run", "robots"])
    assert cli.main(["robots"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split()[1:3] for line in out[1:]}
    assert rows["panda"] == ["7", str(get_model("panda").n_parameters)]
    assert rows["two-link-paper"] == ["2", "8"]


# ------------------------------------------------------------------------------ examples
EXAMPLES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, "examples")


@pytest.mark.parametrize("name", ROBOTS)
def test_every_builtin_robot_has_a_valid_example(name):
    scn = adaptarm.load_scenario(os.path.join(EXAMPLES_DIR, f"{name}.toml"))
    assert scn["robot"]["model"] == name
    assert scn.dof == get_model(name).dof


def test_every_example_scenario_validates():
    files = sorted(f for f in os.listdir(EXAMPLES_DIR) if f.endswith(".toml"))
    assert {f"{name}.toml" for name in ROBOTS} <= set(files)
    for f in files:
        adaptarm.load_scenario(os.path.join(EXAMPLES_DIR, f))


def test_paper_example_on_mujoco_matches_analytic_plant():
    mj = adaptarm.load_scenario(os.path.join(EXAMPLES_DIR, "paper-mujoco.toml")).to_dict()
    assert mj["plant"]["engine"] == "mujoco"
    mj["simulation"].update(duration=1.5, output_dt=0.01)
    ana = copy.deepcopy(mj)
    ana["plant"]["engine"] = "analytic"
    a, m = adaptarm.simulate(ana), adaptarm.simulate(mj)
    np.testing.assert_allclose(m.q, a.q, atol=1e-7)
    np.testing.assert_allclose(m.tau, a.tau, atol=1e-5 * np.abs(a.tau).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7"])
def test_robot_examples_track(name):
    res = adaptarm.simulate(os.path.join(EXAMPLES_DIR, f"{name}.toml"))
    assert np.all(np.abs(res.e[-1]) < 1e-3)
    assert np.all(np.abs(res.e[res.t >= res.t[-1] - 1.0]).max(axis=0) < 1e-3)


@pytest.mark.parametrize("name", ROBOTS)
def test_normalised_example_scenarios_validate_again(name):
    """A validated scenario (every default filled in) is itself a valid scenario."""
    scn = adaptarm.load_scenario(os.path.join(EXAMPLES_DIR, f"{name}.toml"))
    again = adaptarm.load_scenario(scn.to_dict())
    assert again.to_dict() == scn.to_dict()
    a = adaptarm.scenario.build(scn).controller
    b = adaptarm.scenario.build(again).controller
    np.testing.assert_array_equal(a.P_hat0, b.P_hat0)


def test_shared_model_is_safe_across_threads():
    """The cached model is shared; each thread gets its own Pinocchio work buffers, so runs in
    threads (e.g. a threaded Dask scheduler) cannot overwrite each other's intermediate results."""
    import threading

    robot = get_model("ur5")
    rng = np.random.default_rng(12)
    state = tuple(rng.normal(size=6) for _ in range(4))
    expected = robot.regressor(*state) @ robot.parameters
    barrier = threading.Barrier(2)
    seen = {}

    def work(k):
        barrier.wait()  # both threads alive at once
        seen[k] = (robot._data, robot.regressor(*state) @ robot.parameters)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen[0][0] is not seen[1][0] and seen[0][0] is not robot._data
    for _, value in seen.values():
        np.testing.assert_array_equal(value, expected)


@pytest.mark.parametrize("name", ["double-pendulum", "ur5", "panda"])
def test_shared_copies_feed_the_drift_monitor_exactly_at_eq24_limit(name):
    """Single-body columns repeated across rows are copies of one physical parameter; at the
    Eq. (24) limit P_hat = M(A_hat A^-1) P their ratios give a_i / a_1 for every joint."""
    from adaptarm.analysis.drift import ratio_estimate
    from adaptarm.models import get_model

    model = get_model(name)
    groups = model.shared_parameters
    assert groups
    for g in groups:
        np.testing.assert_allclose(model.parameters[list(g)], model.parameters[g[0]])
    rng = np.random.default_rng(3)
    A = rng.uniform(0.4, 1.6, model.dof)
    A_hat = rng.uniform(0.8, 1.2, model.dof)
    P_hat = model.parameters * model.block_scaling(A_hat / A)
    np.testing.assert_allclose(ratio_estimate(P_hat, model, A_hat), A / A[0], rtol=1e-9)


def test_urdf_efforts_are_the_default_torque_limit_of_controller_and_plant(tmp_path, capsys):
    import json
    import xml.etree.ElementTree as ET

    from adaptarm.plants.faults import FaultyPlant
    from adaptarm.realtime import Controller
    from adaptarm.scenario import build_plant, load_scenario, torque_limit_of

    ur5 = get_model("ur5")
    joints = ET.parse(urdf_path("ur5")).getroot().findall("joint")
    moving = [j for j in joints if j.get("type") != "fixed"]
    efforts = [float(j.find("limit").get("effort")) for j in moving]  # a serial chain, in order
    np.testing.assert_array_equal(ur5.torque_limits, efforts)
    assert get_model("double-pendulum").torque_limits is None  # effort 0: no limit
    scn = {
        "robot": {"model": "ur5"},
        "controller": {"K": 10.0},
        "trajectory": {"kind": "cubic", "q0": [0.0] * 6, "qf": [0.1] * 6, "tf": 1.0},
    }
    q, qd = np.full(6, 0.5), np.full(6, 20.0)  # far off: a huge command
    ctrl = Controller.from_scenario(scn)
    tau = ctrl.step(0.0, q, qd)
    assert np.all(np.abs(tau) <= ur5.torque_limits) and np.any(np.abs(tau) == ur5.torque_limits)
    assert f"torque_limit=[{efforts[0]:g}" in repr(ctrl)
    off = dict(scn, plant={"torque_limit": "none"})
    free = Controller.from_scenario(off)
    assert np.any(np.abs(free.step(0.0, q, qd)) > ur5.torque_limits)
    assert "torque_limit=none" in repr(free)
    python = Controller(ur5, ctrl.trajectory, K=10.0)  # the Python argument too
    np.testing.assert_array_equal(python.torque_limit, ur5.torque_limits)
    assert Controller(ur5, ctrl.trajectory, K=10.0, torque_limit="none").torque_limit is None
    # the plant saturates to the same limits, unless switched off
    plant = build_plant(load_scenario(scn), ur5)
    assert isinstance(plant, FaultyPlant)
    np.testing.assert_array_equal(plant.torque_limit, ur5.torque_limits)
    np.testing.assert_array_equal(plant.saturate(np.full((3, 6), 1e4)), np.tile(efforts, (3, 1)))
    assert torque_limit_of(load_scenario(off)) is None
    assert not isinstance(build_plant(load_scenario(off), ur5), FaultyPlant)
    with pytest.raises(ScenarioError, match="plant.torque_limit"):
        load_scenario(dict(scn, plant={"torque_limit": "off"}))
    # run.json reports the limit the plant used
    toml = tmp_path / "s.toml"
    toml.write_text(
        "[plant]\ninput_scaling = [0.6, 0.6]\ntorque_limit = [30.0, 40.0]\n"
        "[controller]\nK = 20.0\n[trajectory]\nqf = [1.0, 2.0]\ntf = 0.2\n"
        "[simulation]\nduration = 0.2\n"
    )
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"]) == 0
    capsys.readouterr()
    assert json.loads((tmp_path / "o" / "run.json").read_text())["torque_limit"] == [30.0, 40.0]


# ------------------------------------------------------------- joints and inertias as written
ARM = """<robot name="arm">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.5 0 0" rpy="0.3 -0.2 0.5"/>
    <inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
    <axis xyz="{axis}"/><limit lower="{lower}" upper="3" effort="10" velocity="5"/>{mimic}</joint>
</robot>
"""


def _arm(tmp_path, **kw):
    fields = dict(ixx=0.1, iyy=0.1, izz=0.1, axis="0 0 1", lower=-3, mimic="")
    fields.update(kw)
    return _write(tmp_path, "arm.urdf", ARM.format(**fields))


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"axis": "0 0 0"}, "joint 'j2' has axis xyz='0 0 0'"),
        ({"lower": 3.5}, "joint 'j2' has limit lower=3.5 > upper=3"),
        ({"mimic": '<mimic joint="j1" multiplier="1"/>'}, "joint 'j2' mimics joint 'j1'"),
    ],
)
def test_joints_the_urdf_parser_would_misread_are_refused_naming_the_joint(
    tmp_path, change, needle
):
    with pytest.raises(ModelError, match=needle) as exc:
        from_urdf(_arm(tmp_path, **change))
    assert "\n" not in str(exc.value)


def test_a_locked_mimic_joint_is_fine_and_limits_are_kept(tmp_path):
    robot = from_urdf(_arm(tmp_path, mimic='<mimic joint="j1"/>'), locked_joints=["j2"])
    assert robot.joint_names == ("j1",)
    lo, hi = from_urdf(_arm(tmp_path, lower=-2.0)).joint_limits
    np.testing.assert_array_equal(lo, [-3.0, -2.0])
    np.testing.assert_array_equal(hi, [3.0, 3.0])


# principal moments of pybullet's xArm6 link: 0.00306 + 0.02364 < 0.02690 by a rounding
XARM = {"ixx": 0.00306, "iyy": 0.02364, "izz": 0.02690}


def test_an_inertia_off_the_triangle_inequality_names_the_way_out(tmp_path):
    with pytest.raises(ModelError, match="physically impossible inertia.*balance_inertia"):
        from_urdf(_arm(tmp_path, **XARM))


def test_balance_inertia_moves_it_to_the_nearest_valid_inertia_and_says_so(tmp_path):
    import pinocchio as pin

    with pytest.warns(UserWarning, match=r"link 'l2': inertia balanced") as record:
        robot = from_urdf(_arm(tmp_path, **XARM), balance_inertia=True)
    assert len(record) == 1 and "\n" not in str(record[0].message)
    # the balanced inertia about the centre of mass, in the link's inertial frame
    inertial = robot.pin_model.inertias[2]
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    balanced = R.T @ np.asarray(inertial.inertia) @ R
    eig = np.linalg.eigvalsh(balanced)
    assert 2 * eig.max() <= eig.sum() * (1 + 1e-12)  # now on the triangle inequality's edge
    np.testing.assert_allclose(eig.max(), eig[:2].sum(), rtol=1e-12)
    # the nearest such inertia: the distance is that of the original to the plane I1 + I2 = I3
    original = np.diag([XARM["ixx"], XARM["iyy"], XARM["izz"]])
    gap = XARM["izz"] - XARM["ixx"] - XARM["iyy"]
    np.testing.assert_allclose(np.linalg.norm(balanced - original), gap / np.sqrt(3), rtol=1e-9)
    np.testing.assert_allclose(balanced - np.diag(np.diag(balanced)), 0.0, atol=1e-15)
    assert robot.balance_inertia and pickle.loads(pickle.dumps(robot)).balance_inertia


def test_scenario_balance_inertia_key(tmp_path):
    urdf = str(_arm(tmp_path, **XARM))
    with pytest.raises(ScenarioError, match="robot.urdf: .*balance_inertia = true"):
        adaptarm.load_scenario(_scenario({"urdf": urdf}))
    with pytest.warns(UserWarning, match="inertia balanced"):
        scn = adaptarm.load_scenario(_scenario({"urdf": urdf, "balance_inertia": True}))
    assert scn["robot"]["balance_inertia"] is True and scn.model().balance_inertia
    with pytest.raises(ScenarioError, match="robot.balance_inertia: only allowed with robot.urdf"):
        adaptarm.load_scenario(_scenario({"model": "two-link-paper", "balance_inertia": True}))


def test_the_balancing_warning_is_one_line_on_the_command_line(tmp_path, capsys):
    """From the command line the inertia's change is one line, ``adaptarm: warning: ...``,
    not Python's two-line warning with its source line."""
    from adaptarm import cli

    urdf = _arm(tmp_path, **XARM)
    scn = tmp_path / "s.toml"
    scn.write_text(
        f'[robot]\nurdf = "{urdf}"\nbalance_inertia = true\n'
        "[plant]\ninput_scaling = [0.6, 1.4]\n"
        "[controller]\nK = 0.5\ngamma = 1.0\ninitial_parameter_scale = 0.5\n"
        "[trajectory]\nq0 = [0.0, 0.0]\nqf = [0.5, -0.5]\ntf = 0.2\n"
        "[simulation]\nduration = 0.2\noutput_dt = 0.05\n"
    )
    assert cli.main(["run", str(scn), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "inertia balanced" in ln]
    assert len(lines) == 1 and lines[0].startswith("adaptarm: warning: URDF "), err
    assert "link 'l2': inertia balanced" in lines[0]
    assert "UserWarning" not in err and "warnings.warn" not in err, err


def test_a_mimic_joint_can_be_kept_independent_when_asked(tmp_path):
    """The refusal names the way out; with mimic='independent' the follower stays a joint of
    its own (as Pinocchio's parser makes it), and the option survives a pickle."""
    import pickle

    path = _arm(tmp_path, mimic='<mimic joint="j1" multiplier="1"/>')
    with pytest.raises(ModelError, match="mimic='independent'"):
        from_urdf(path)
    robot = from_urdf(path, mimic="independent")
    assert robot.dof == 2 and robot.mimic == "independent"
    assert pickle.loads(pickle.dumps(robot)).mimic == "independent"
    with pytest.raises(ModelError, match="mimic must be 'refuse' or 'independent'"):
        from_urdf(path, mimic="follow")
