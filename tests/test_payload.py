"""A payload attached to the last link during a run: the new true P' = P + dP of every model
(against direct recomputations: modified link data, Pinocchio with the payload in the last
body), the plants that switch at the attachment (analytic, Pinocchio, MuJoCo, the compiled
loop), the closed loop that recovers, the Result's piecewise truth, and bad input."""

from __future__ import annotations

import copy
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.analysis import dissipation
from adaptarm.batch import run_batch
from adaptarm.cli import main
from adaptarm.errors import ModelError, ScenarioError
from adaptarm.jit.capability import supports
from adaptarm.models import PlanarChain, TwoLinkPlanar, get_model
from adaptarm.models.friction import WithFriction
from adaptarm.models.payload import Payload, payload_parameters, with_payload
from adaptarm.models.two_link import PAPER_PHYSICAL
from adaptarm.plants import AnalyticPlant
from adaptarm.scenario import build, build_sensor, load_scenario, read_toml
from test_engines_agree import assert_results_agree

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "payload.toml"

#: a payload with a full inertia (about its centre of mass) off the link's axis in z
BODY = Payload(
    0.8, (0.9, 0.0, 0.05), ((0.012, 0.001, 0.0), (0.001, 0.02, 0.002), (0.0, 0.002, 0.018))
)


def _states(n, k=5, seed=7):
    rng = np.random.default_rng(seed)
    return [tuple(rng.normal(0.0, s, n) for s in (1.5, 1.0, 1.0, 2.0)) for _ in range(k)]


# ------------------------------------------------------------------------------ P' = P + dP
@pytest.mark.parametrize("payload", [Payload(1.5, (1.2, 0.0, 0.0)), BODY])
def test_two_link_dP_matches_the_arm_rebuilt_from_modified_link_data(payload):
    phys = dict(PAPER_PHYSICAL)
    m2, lc2, I2 = phys["m2"], phys["lc2"], phys["I2"]
    mp, (cx, _, _) = payload.mass, payload.com
    m = m2 + mp
    lc = (m2 * lc2 + mp * cx) / m
    # link 2 with the payload: its moment of inertia about the combined centre of mass
    I = I2 + m2 * (lc2 - lc) ** 2 + payload.inertia_matrix[2, 2] + mp * (cx - lc) ** 2
    phys.update(m2=m, lc2=lc, I2=I)
    direct = TwoLinkPlanar.from_physical(**phys).parameters
    for arm in (TwoLinkPlanar.paper(), TwoLinkPlanar()):  # P alone: the paper's realisation
        np.testing.assert_allclose(payload_parameters(arm, payload), direct, rtol=0, atol=1e-12)
        after = with_payload(arm, payload)
        np.testing.assert_allclose(after.parameters, direct, rtol=0, atol=1e-12)
    # the paper's example: a 1.5 kg point mass at twice lc2 on the paper's arm
    if not payload.inertia_matrix.any():
        P = payload_parameters(TwoLinkPlanar(), payload)
        np.testing.assert_allclose(
            P[:5],
            [
                1.66 + 1.5 * 2.44,
                0.42 + 2.16,
                0.63 + 1.8,
                3.75 + 1.5 * phys["g"],
                1.25 + 1.8 * phys["g"],
            ],
            rtol=1e-12,
        )


def test_dP_is_linear_in_the_payloads_inertial_parameters():
    arm, chain = TwoLinkPlanar(), PlanarChain.example(3)
    a, b = Payload(0.7, (0.3, 0.0, 0.0)), Payload(1.1, (0.8, 0.0, 0.2), BODY.inertia)
    both_m = a.mass + b.mass  # a and b as one rigid body (their 10 parameters add)
    c = np.array(a.com) * a.mass / both_m + np.array(b.com) * b.mass / both_m
    I_o = a.inertia_at_origin + b.inertia_at_origin
    I_c = I_o - both_m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    ab = Payload(both_m, tuple(c), I_c)
    np.testing.assert_allclose(
        ab.dynamic_parameters(), a.dynamic_parameters() + b.dynamic_parameters(), atol=1e-14
    )
    for model in (arm, chain):
        P = model.parameters
        dP = lambda p: payload_parameters(model, p) - P  # noqa: B023, E731
        np.testing.assert_allclose(dP(ab), dP(a) + dP(b), rtol=0, atol=1e-12)


def test_planar_chain_dP_matches_the_chain_rebuilt_with_the_payload():
    chain = PlanarChain.example(3)
    p = BODY
    m, lc, I = chain.masses.copy(), chain.com.copy(), chain.inertias.copy()
    mn = m[-1] + p.mass
    lcn = (m[-1] * lc[-1] + p.mass * p.com[0]) / mn
    I[-1] = (
        I[-1]
        + m[-1] * (lc[-1] - lcn) ** 2
        + p.inertia_matrix[2, 2]
        + p.mass * (p.com[0] - lcn) ** 2
    )
    m[-1], lc[-1] = mn, lcn
    direct = PlanarChain(chain.lengths, m, lc, I, g=chain.g).parameters
    np.testing.assert_allclose(payload_parameters(chain, p), direct, rtol=0, atol=1e-12)
    assert np.count_nonzero(payload_parameters(chain, p) - chain.parameters) == 3 + 3 + 2
    # and the rebuilt chain's dynamics are the regressor's with P'
    after = with_payload(chain, p)
    for q, qd, qr_d, qr_dd in _states(3):
        rhs = after.mass_matrix(q) @ qr_dd + after.coriolis_matrix(q, qd) @ qr_d + after.gravity(q)
        np.testing.assert_allclose(chain.regressor(q, qd, qr_d, qr_dd) @ direct, rhs, atol=1e-12)


def test_friction_model_keeps_its_friction_columns():
    fm = WithFriction(
        TwoLinkPlanar.paper(), viscous=[0.3, 0.2], coulomb=[0.1, 0.05], armature=[0.01, 0.02]
    )
    P2 = payload_parameters(fm, BODY)
    np.testing.assert_array_equal(P2[fm._fric_cols.ravel()], fm.parameters[fm._fric_cols.ravel()])
    np.testing.assert_allclose(P2[fm._base_cols], payload_parameters(fm.base, BODY), atol=0)
    np.testing.assert_allclose(with_payload(fm, BODY).parameters, P2, atol=1e-15)


@pytest.mark.parametrize("name", ["double-pendulum", "panda"])
def test_urdf_dP_matches_pinocchio_with_the_payload_in_the_last_body(name):
    pin = pytest.importorskip("pinocchio")
    robot = get_model(name)
    P2 = payload_parameters(robot, BODY)
    # independently: Pinocchio's model with the payload appended to the last body's inertia
    model = pin.Model(robot.pin_model)
    j = model.njoints - 1
    model.inertias[j] = model.inertias[j] + pin.Inertia(
        BODY.mass, np.array(BODY.com), BODY.inertia_matrix
    )
    data = model.createData()
    assert not np.allclose(P2, robot.parameters)
    for q, qd, qr_d, qr_dd in _states(robot.dof):
        cfg = robot.coordinates(q)
        M = pin.crba(model, data, cfg)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, cfg, qd).copy()
        G = pin.computeGeneralizedGravity(model, data, cfg).copy()
        rhs = M @ qr_dd + C @ qr_d + G
        # the same regressor Psi (kinematics only) times the new parameters
        np.testing.assert_allclose(
            robot.regressor(q, qd, qr_d, qr_dd) @ P2,
            rhs,
            rtol=0,
            atol=1e-12 * max(1.0, np.abs(rhs).max()),
        )
    # linear in the payload: twice the mass at the same place, twice dP
    a, b = Payload(0.5, (0.0, 0.02, 0.1)), Payload(1.0, (0.0, 0.02, 0.1))
    np.testing.assert_allclose(
        payload_parameters(robot, b) - robot.parameters,
        2 * (payload_parameters(robot, a) - robot.parameters),
        rtol=0,
        atol=1e-12,
    )


def test_planar_models_refuse_a_centre_of_mass_off_the_link_axis():
    with pytest.raises(ModelError, match=r"com\[1\]: must be 0"):
        payload_parameters(TwoLinkPlanar(), Payload(1.0, (0.5, 0.1, 0.0)))
    with pytest.raises(ModelError, match="link data"):
        payload_parameters(TwoLinkPlanar([2.0, 0.5, 0.6, 3.0, 1.0, 0.5, 0.6, 1.0]), BODY)


# ------------------------------------------------------------------------------------ plants
@pytest.mark.parametrize("name", ["double-pendulum", "panda", "two-link-paper"])
def test_mujoco_plant_matches_pinocchio_and_analytic_before_and_after(name):
    pytest.importorskip("mujoco")
    from adaptarm.plants.mujoco import MujocoPlant
    from adaptarm.plants.pinocchio import PinocchioPlant

    robot = get_model(name)
    p = Payload(BODY.mass, BODY.com, BODY.inertia, at=1.0)
    if name == "two-link-paper":
        p = Payload(1.5, (1.2, 0.0, 0.1), BODY.inertia, at=1.0)
    A = np.linspace(0.6, 1.2, robot.dof)
    mj = MujocoPlant(robot, A, payload=p)
    ref = (
        AnalyticPlant(robot, A, payload=p)
        if name == "two-link-paper"
        else PinocchioPlant(robot, A, payload=p)
    )
    plain = AnalyticPlant(robot, A) if name == "two-link-paper" else PinocchioPlant(robot, A)
    for q, qd, _, tau in _states(robot.dof, 3):
        for t in (0.5, 1.5, 0.5, 1.0):  # back and forth: the MjModel is rewritten each time
            a_mj, a_ref = mj.acceleration(t, q, qd, tau), ref.acceleration(t, q, qd, tau)
            np.testing.assert_allclose(a_mj, a_ref, rtol=1e-6, atol=1e-6 * np.abs(a_ref).max())
        a_before = plain.acceleration(0.0, q, qd, tau)
        np.testing.assert_allclose(ref.acceleration(0.99, q, qd, tau), a_before, atol=1e-12)
        assert np.abs(ref.acceleration(1.0, q, qd, tau) - a_before).max() > 1e-3
    # on an integration piece the midpoint decides, so both ends see the same plant
    piece = mj.piece(0.999, 1.0)
    q, qd, _, tau = _states(robot.dof, 1)[0]
    np.testing.assert_allclose(
        piece.acceleration(1.0, q, qd, tau),
        plain.acceleration(1.0, q, qd, tau),
        rtol=1e-6,
        atol=1e-6 * np.abs(a_before).max(),
    )
    for plant in (mj, ref):  # plants pickle with their payload (parallel sweeps)
        back = pickle.loads(pickle.dumps(plant))
        np.testing.assert_allclose(
            back.acceleration(2.0, q, qd, tau), plant.acceleration(2.0, q, qd, tau), rtol=1e-12
        )


def _double_pendulum(engine):
    return {
        "robot": {"model": "double-pendulum"},
        "plant": {
            "engine": engine,
            "input_scaling": [0.7, 1.3],
            "payload": {
                "at": 1.0,
                "mass": 0.2,
                "com": [0.0, 0.0, 0.15],
                "inertia": [2e-4, 0.0, 0.0, 2e-4, 0.0, 1e-4],
            },
        },
        "controller": {
            "law": "adaptive",
            "K": [0.2, 0.1],
            "gamma": 0.5,
            "filter": {"lambda": 5.0},
            "initial_parameter_scale": 0.8,
        },
        "trajectory": {
            "kind": "sines",
            "offset": [0.3, -0.2],
            "amplitude": [[0.4], [0.5]],
            "frequency": [[0.5], [0.8]],
        },
        "simulation": {"duration": 2.0, "mode": "sampled", "rate_hz": 1000.0, "output_dt": 0.01},
    }


@pytest.mark.slow
def test_mujoco_and_pinocchio_closed_loops_agree_with_a_payload():
    pytest.importorskip("mujoco")
    runs = {e: adaptarm.simulate(_double_pendulum(e)) for e in ("pinocchio", "mujoco")}
    a, b = runs["pinocchio"], runs["mujoco"]
    # the Pinocchio plant's payload runs in the compiled loop, MuJoCo's in the Python loop
    assert (a.solver["engine"], b.solver["engine"]) == ("compiled", "python")
    np.testing.assert_allclose(b.q, a.q, atol=1e-8)
    np.testing.assert_allclose(b.P_hat, a.P_hat, atol=1e-8)
    assert a.parameter_change_at == b.parameter_change_at == 1.0
    np.testing.assert_allclose(
        a.true_parameters_after,
        payload_parameters(
            get_model("double-pendulum"),
            Payload(0.2, (0.0, 0.0, 0.15), [2e-4, 0, 0, 2e-4, 0, 1e-4]),
        ),
        atol=1e-12,
    )
    np.testing.assert_array_equal(a.true_parameters_after, b.true_parameters_after)
    # the payload changes the motion (by far more than the plants differ)
    raw = _double_pendulum("pinocchio")
    del raw["plant"]["payload"]
    assert np.abs(adaptarm.simulate(raw).q - a.q).max() > 1e-4


@pytest.mark.parametrize("friction", [False, True])
def test_urdf_payload_runs_compiled_and_agrees_with_the_python_loop(friction):
    """The compiled loop's URDF plant switches to the bodies' inertias with the payload (its
    kernels read them from the robot's geometry) and V to P' at payload.at, inside a sample
    period: the Python loop, whose plant is Pinocchio's ABA on the model with the payload,
    gives the same run; with friction the plant's friction columns stay as they were."""
    raw = _double_pendulum("pinocchio")
    raw["simulation"]["duration"] = 1.6
    raw["plant"]["payload"]["at"] = 1.0005
    if friction:
        raw["plant"].update(viscous=[0.02, 0.01], coulomb=[0.01, 0.005])
    scn = load_scenario(raw)
    o = build(scn)
    assert supports(o.plant, o.controller, build_sensor(scn)) is None
    py = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="python")))
    cc = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="compiled")))
    assert cc.solver["engine"] == "compiled" and py.solver["engine"] == "python"
    assert_results_agree(cc, py)
    assert cc.parameter_change_at == 1.0005
    # the payload changes the motion, by far more than the engines differ
    del raw["plant"]["payload"]
    bare = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="compiled")))
    t = cc.t
    np.testing.assert_array_equal(bare.q[t <= 1.0], cc.q[t <= 1.0])
    assert np.abs(bare.q - cc.q).max() > 1e-4


# ------------------------------------------------------------------------------- closed loop
def _example(**sim):
    raw = read_toml(EXAMPLE)
    raw["simulation"].update(sim)
    return raw


@pytest.fixture(scope="module")
def example_runs():
    raw = _example()
    non = copy.deepcopy(raw)
    non["controller"]["law"] = "non-adaptive"
    del non["controller"]["gamma"]
    return adaptarm.simulate(raw), adaptarm.simulate(non)


def test_adaptive_law_recovers_tracking_after_the_payload(example_runs):
    res, non = example_runs
    assert res.solver["engine"] == "compiled"
    t = res.t
    err = lambda r, a, b: np.abs(r.e[(t >= a) & (t < b)]).max()  # noqa: E731
    assert err(res, 3.0, 4.0) > 2 * err(res, 2.0, 3.0)  # the payload disturbs the arm
    assert err(res, 8.0, 10.0) < 0.1 * err(res, 3.0, 4.0)  # and adaptation recovers
    assert err(res, 8.0, 10.0) < 0.05 * err(non, 8.0, 10.0)  # fixed estimates do not
    assert err(non, 8.0, 10.0) > 0.5


def test_result_and_metrics_carry_the_truth_after_the_change(example_runs):
    res, _ = example_runs
    arm = TwoLinkPlanar.paper()
    p = Payload(1.5, (1.2, 0.0, 0.0), at=3.0)
    P2 = payload_parameters(arm, p)
    scale = arm.block_scaling(np.ones(2) / 0.6)
    assert res.parameter_change_at == 3.0
    np.testing.assert_allclose(res.true_parameters, arm.parameters, atol=0)
    np.testing.assert_allclose(res.true_parameters_after, P2, atol=1e-15)
    np.testing.assert_allclose(res.target_parameters_after, P2 * scale, atol=1e-14)
    at = res.target_parameters_at(res.t)
    np.testing.assert_array_equal(
        at[res.t < 3.0], np.broadcast_to(res.target_parameters, (np.sum(res.t < 3.0), 8))
    )
    np.testing.assert_array_equal(at[res.t >= 3.0][0], res.target_parameters_after)
    m = res.metrics()["parameter_error"]
    assert m["to_scaled_true"] == pytest.approx(np.linalg.norm(res.P_hat[-1] - P2 * scale))
    assert m["to_true"] == pytest.approx(np.linalg.norm(res.P_hat[-1] - P2))


def test_lyapunov_function_falls_on_each_side_of_the_change_and_balances():
    # continuous, tight tolerances: V of Eq. (A1) with the true D, P before and D', P' after
    raw = _example(duration=5.0, output_dt=0.0005, rtol=1e-10, atol=1e-12)
    for key in ("mode", "rate_hz"):
        raw["simulation"].pop(key)
    raw["plant"]["payload"]["at"] = 2.5
    res = adaptarm.simulate(raw)
    ctrl = build(load_scenario(raw)).controller
    t, V = res.t, res.V
    assert np.all(np.isfinite(V))
    for piece in (t < 2.5, t >= 2.5):
        tp, Vp = t[piece], V[piece]
        assert np.diff(Vp).max() <= 1e-8 * Vp[0]
        W = dissipation(ctrl, res.input_scaling, tp, res.r[piece])
        assert abs((Vp[0] - Vp[-1]) - W[-1]) <= 5e-5 * W[-1]  # the trapezoid's error
        assert W[-1] > 0.03 * Vp[0]
    # at the change eta = P' - M(A A_hat^-1) P_hat jumps: V rises once, by the new truth,
    # which metrics.json's max_increase does not count as a rise of V
    k = np.flatnonzero(t >= 2.5)[0]
    assert V[k] > 2 * V[k - 1]
    lyap = res.metrics()["lyapunov"]
    assert 0.0 <= lyap["max_increase"] <= 1e-8 * V[0]
    assert lyap["V_final"] == pytest.approx(V[-1])


def test_compiled_and_python_loops_agree_with_a_payload():
    raw = _example(duration=2.0, output_dt=0.01)
    raw["plant"]["payload"]["at"] = 1.2345  # inside a sample period
    raw["plant"]["payload"]["inertia"] = [[0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.015]]
    raw["plant"]["viscous"] = [0.2, 0.1]  # friction and an actuator fault as well
    raw["plant"]["input_scaling_change"] = {"kind": "step", "at": 0.7, "to": [0.5, 0.7]}
    py = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="python")))
    cc = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="compiled")))
    assert cc.solver["engine"] == "compiled" and py.solver["engine"] == "python"
    assert_results_agree(cc, py)
    assert cc.parameter_change_at == 1.2345


def test_compiled_and_python_loops_agree_on_a_planar_chain_with_a_payload():
    raw = {
        "robot": {"model": "planar-3link"},
        "plant": {
            "input_scaling": [0.8, 1.1, 0.9],
            "payload": {
                "at": 0.5,
                "mass": 0.7,
                "com": [0.35, 0.0, 0.0],
                "inertia": [[1e-3, 0, 0], [0, 2e-3, 0], [0, 0, 2.5e-3]],
            },
        },
        "controller": {
            "law": "adaptive",
            "K": [20.0, 10.0, 5.0],
            "Ki": [5.0, 2.0, 1.0],
            "gamma": 0.5,
            "initial_parameter_scale": 0.8,
        },
        "trajectory": {
            "kind": "sines",
            "offset": [0.2, -0.3, 0.4],
            "amplitude": [[0.4], [0.3], [0.5]],
            "frequency": [[0.4], [0.6], [0.9]],
        },
        "simulation": {"duration": 1.0, "mode": "sampled", "rate_hz": 1000.0, "output_dt": 0.01},
    }
    py = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="python")))
    cc = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="compiled")))
    assert_results_agree(cc, py)
    chain = get_model("planar-3link")
    np.testing.assert_allclose(
        cc.true_parameters_after,
        with_payload(
            chain, Payload(0.7, (0.35, 0.0, 0.0), [[1e-3, 0, 0], [0, 2e-3, 0], [0, 0, 2.5e-3]])
        ).parameters,
        atol=0,
    )


def test_batch_runs_payload_scenarios_with_their_change():
    raw = _example(duration=4.0, output_dt=0.01)
    plain = copy.deepcopy(raw)
    del plain["plant"]["payload"]
    rows = run_batch([raw, plain], parallel=False)
    single = adaptarm.simulate(raw).metrics()
    assert rows[0]["status"] == "ok"
    assert rows[0]["parameter_error_to_true"] == pytest.approx(
        single["parameter_error"]["to_true"], rel=1e-12
    )
    assert rows[0]["rms_error_1"] != pytest.approx(rows[1]["rms_error_1"], rel=1e-3)


# --------------------------------------------------------------------------------- bad input
BAD = [
    ({"mass": -1.5}, "plant.payload.mass: must be positive"),
    ({"mass": float("nan")}, "plant.payload.mass: must be finite"),
    ({"com": [1.2, 0.0]}, "plant.payload.com: must have 3 entries"),
    ({"com": [1.2, float("inf"), 0.0]}, r"plant.payload.com\[1\]: must be finite"),
    ({"com": [1.2, 0.1, 0.0]}, r"plant.payload.com\[1\]: must be 0"),
    (
        {"inertia": [[0.01, 0, 0], [0, -0.01, 0], [0, 0, 0.01]]},
        "plant.payload.inertia: must be positive definite",
    ),
    (
        {"inertia": [0.01, 0.0, 0.0, 0.01, 0.0, 0.05]},
        "plant.payload.inertia: violates the triangle inequality",
    ),
    (
        {"inertia": [[0.01, 0.002, 0], [0, 0.01, 0], [0, 0, 0.01]]},
        "plant.payload.inertia: must be symmetric",
    ),
    ({"inertia": [0.01, 0.01, 0.01]}, "plant.payload.inertia: must be a 3x3 matrix or 6 numbers"),
    ({"at": 10.0}, r"plant.payload.at: must be inside the run \[0, 10.0\)"),
    ({"at": -1.0}, "plant.payload.at: must not be negative"),
    ({"where": "tip"}, "plant.payload.where: unknown key"),
]


@pytest.mark.parametrize(
    "change, message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(BAD)]
)
def test_bad_payload_is_a_one_line_error(change, message):
    raw = _example()
    raw["plant"]["payload"].update(change)
    with pytest.raises(ScenarioError, match=message) as err:
        load_scenario(raw)
    assert "\n" not in str(err.value)


def test_bad_payload_from_the_command_line_exits_2_and_writes_nothing(tmp_path, capsys):
    text = EXAMPLE.read_text().replace("mass = 1.5", "mass = -1.5")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "plant.payload.mass: must be positive" in err and "\n" not in err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize(
    "change, key",
    [
        ({"mass": 1e300}, "mass"),
        ({"inertia": [1e300, 0.0, 0.0, 1e300, 0.0, 1e300]}, "inertia"),
        ({"mass": 1e200, "com": [1e200, 0.0, 0.0]}, "mass"),
        ({"com": [1e300, 0.0, 0.0]}, "com"),
    ],
)
def test_payload_values_beyond_float_range_name_the_key_without_warnings(change, key):
    raw = _example()
    raw["plant"]["payload"].update(change)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would be an error here
        with pytest.raises(ScenarioError) as err:
            scn = load_scenario(raw)
            build(scn)
    assert str(err.value).startswith(f"plant.payload.{key}: ") and "\n" not in str(err.value)


# ---------------------------------------------------------------- drift monitor's excitation
def _waypoints(**dm):
    raw = read_toml(EXAMPLE.parent / "waypoints.toml")
    raw["simulation"] = {"duration": 6.0, "mode": "sampled", "rate_hz": 1000.0, "output_dt": 0.01}
    raw["drift_monitor"] = dm
    return raw


def test_excitation_window_and_threshold_are_drift_monitor_keys():
    default = adaptarm.simulate(_waypoints()).metrics()["drift_monitor"]
    assert default["excitation_window"] == 5.0 and default["excitation_threshold"] == 1e-3
    assert default["excited"] == [True, True]
    # a threshold no window reaches (a perfectly conditioned information matrix): no estimate
    strict = adaptarm.simulate(_waypoints(excitation_threshold=0.999)).metrics()["drift_monitor"]
    assert strict["excitation_threshold"] == 0.999 and strict["excited"] == [False, False]
    assert strict["ratio_estimate"][1] == "not excited"
    # a window too short to hold two move directions: row 1 never excited
    short = adaptarm.simulate(_waypoints(excitation_window=0.05)).metrics()["drift_monitor"]
    assert short["excitation_window"] == 0.05 and short["excited"][0] is False
    # the compiled batch applies the same keys
    rows = run_batch([_waypoints(excitation_threshold=0.999), _waypoints()], parallel=False)
    assert rows[0]["drift_monitor_excited_1"] == 0 and rows[1]["drift_monitor_excited_1"] == 1


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("excitation_window", 0.0, "drift_monitor.excitation_window: must be positive"),
        ("excitation_window", "5", "drift_monitor.excitation_window: must be a number"),
        ("excitation_threshold", 1.5, r"drift_monitor.excitation_threshold: must lie in \(0, 1\]"),
        ("excitation_threshold", -1e-3, "drift_monitor.excitation_threshold: must be positive"),
    ],
)
def test_bad_excitation_keys_are_one_line_errors(key, value, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(_waypoints(**{key: value}))


def test_realtime_controller_uses_the_scenarios_excitation_keys():
    from adaptarm.realtime import Controller, ControllerState

    for dm, excited in (({}, [True, True]), ({"excitation_threshold": 0.999}, [False, False])):
        ctrl = Controller.from_scenario(_waypoints(**dm))
        x = ctrl.state().x.copy()
        ctrl.restore(ControllerState(4.0, x, np.zeros_like(x), ctrl.fingerprint))
        assert ctrl.excited().tolist() == excited


def test_written_metrics_carry_units_and_the_V_figure_marks_the_payload_change(tmp_path):
    """metrics.json says the unit of each entry and that lyapunov.max_increase leaves out the
    step of V at the payload change; the V figure marks the change where V jumps."""
    import json

    import matplotlib.pyplot as plt

    from adaptarm.commands._outputs import write_run
    from adaptarm.plots import lyapunov_figure

    res = adaptarm.simulate(_example(duration=4.0, output_dt=0.01))
    write_run(tmp_path, res, plots=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["units"]["rms_error"] == "rad" and m["units"]["max_abs_torque"] == "N m"
    assert m["units"]["duration"] == "s" and set(m["units"]) <= set(m)
    note = m["lyapunov"]["max_increase_excludes"]
    assert "payload change" in note and f"t = {res.parameter_change_at:g} s" in note
    fig = lyapunov_figure({"adaptive": res})
    marks = [ln for ln in fig.axes[0].get_lines() if "payload change" in ln.get_label()]
    assert len(marks) == 1 and np.all(np.asarray(marks[0].get_xdata()) == res.parameter_change_at)
    plt.close(fig)
    # without a change: units, no note, no mark
    raw = _example(duration=1.0, output_dt=0.01)
    del raw["plant"]["payload"]
    plain_run = adaptarm.simulate(raw)
    write_run(tmp_path, plain_run, plots=False, prefix="plain_")
    m = json.loads((tmp_path / "plain_metrics.json").read_text())
    assert "units" in m and "max_increase_excludes" not in m["lyapunov"]
    fig = lyapunov_figure({"adaptive": plain_run})
    assert not [ln for ln in fig.axes[0].get_lines() if "payload" in ln.get_label()]
    plt.close(fig)
