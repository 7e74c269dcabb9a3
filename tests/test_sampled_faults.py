"""Sampled-data engine and the fault models: agreement with continuous time, convergence order,
sensor and actuator fault identities, and tracking of the paper's arm under realistic faults."""

import copy
import math

import numpy as np
import pytest

import adaptarm
from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.plants.faults import Disturbance, FaultyPlant, InputScalingChange, Sensor

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]  # Eq. (28)

PAPER = {
    "plant": {"input_scaling": [0.6, 0.6]},
    "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 0.5, "initial_parameters": P_HAT0},
    "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {"duration": 2.0, "output_dt": 0.02, "rtol": 1e-10, "atol": 1e-12},
}


def _sampled(scn, rate, substeps=1, **plant):
    s = copy.deepcopy(scn)
    s["simulation"].update(mode="sampled", rate_hz=rate, substeps=substeps)
    for key in ("rtol", "atol"):  # the continuous solver's tolerances do not apply
        s["simulation"].pop(key, None)
    s["plant"].update(plant)
    return s


@pytest.fixture(scope="module")
def continuous():
    return adaptarm.simulate(PAPER)


def test_sampled_1khz_matches_continuous(continuous):
    # measured: max |dq| = 3.6e-4 rad, max |dP_hat| = 4.2e-3, max |dtau| = 0.12 N m
    res = adaptarm.simulate(_sampled(PAPER, 1000, substeps=2))
    np.testing.assert_array_equal(res.t, continuous.t)
    assert np.abs(res.q - continuous.q).max() < 5e-4
    assert np.abs(res.P_hat - continuous.P_hat).max() < 6e-3
    assert np.abs(res.tau - continuous.tau).max() < 0.2


def test_sampled_converges_to_continuous_at_first_order(continuous):
    # forward Euler in the controller and the zero-order hold are both first order in h
    errs = []
    for rate in (250, 500, 1000, 2000):
        res = adaptarm.simulate(_sampled(PAPER, rate))
        errs.append(np.abs(res.q - continuous.q).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 1.0) < 0.1), orders


# ------------------------------------------------------------------------------- the sensor
def test_sensor_ideal_is_identity():
    s = Sensor(2, 1e-3)
    q, qd = np.array([0.1, -0.2]), np.array([1.0, 2.0])
    qm, qdm = s.measure(q, qd)
    assert s.ideal
    np.testing.assert_array_equal(qm, q)
    np.testing.assert_array_equal(qdm, qd)


def test_encoder_quantisation_and_differentiated_velocity():
    counts, h = 4096, 1e-3
    s = Sensor(2, h, encoder_counts=counts, velocity="differentiated")
    delta = 2 * math.pi / counts
    rng = np.random.default_rng(3)
    prev = None
    for _ in range(50):
        q = rng.uniform(-3, 3, 2)
        qm, qdm = s.measure(q, np.zeros(2))
        assert np.all(np.abs(qm - q) <= delta / 2 + 1e-15)  # nearest count
        np.testing.assert_allclose(qm / delta, np.round(qm / delta), atol=1e-9)
        if prev is not None:
            np.testing.assert_allclose(qdm, (qm - prev) / h, rtol=1e-12)
        prev = qm


def test_sensor_delay_is_exact_and_noise_repeatable():
    s = Sensor(2, 1e-3, delay_samples=3, position_noise=1e-3, velocity_noise=1e-2, seed=7)
    q_true = [np.array([k, -k], float) for k in range(20)]
    out = [s.measure(q, 2 * q)[0] for q in q_true]
    s.reset()
    again = [s.measure(q, 2 * q)[0] for q in q_true]
    np.testing.assert_array_equal(np.array(out), np.array(again))  # same seed, same noise
    ref = Sensor(2, 1e-3, position_noise=1e-3, velocity_noise=1e-2, seed=7)
    undelayed = [ref.measure(q, 2 * q)[0] for q in q_true]
    for k in range(3, 20):
        np.testing.assert_array_equal(out[k], undelayed[k - 3])
    for k in range(3):
        np.testing.assert_array_equal(out[k], undelayed[0])  # first sample held


def test_sensor_noise_statistics():
    s = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=0)
    z = np.zeros(2)
    samples = np.array([np.concatenate(s.measure(z, z)) for _ in range(20000)])
    np.testing.assert_allclose(samples.std(axis=0), [1e-4, 1e-4, 1e-3, 1e-3], rtol=0.03)
    bound = 4 * np.array([1e-4, 1e-4, 1e-3, 1e-3]) / np.sqrt(20000)
    assert np.all(np.abs(samples.mean(axis=0)) < bound)


def test_engine_feeds_the_controller_the_sensor_output():
    scn = copy.deepcopy(PAPER)
    scn["simulation"].update(duration=0.2, output_dt=1e-3)
    res = adaptarm.simulate(
        _sampled(
            scn,
            1000,
            noise={"position": 1e-4, "velocity": 0.0, "seed": 1},
            encoder_counts=65536,
            delay_samples=1,
        )
    )
    qm, q = res.extra["q_measured"], res.q
    delta = 2 * math.pi / 65536
    np.testing.assert_allclose(qm / delta, np.round(qm / delta), atol=1e-6)  # on counts
    dq = qm[1:] - q[:-1]  # one sample late
    assert np.abs(dq).max() < 5 * 1e-4 + delta / 2
    assert 0.7e-4 < dq.std() < 1.3e-4  # the noise
    np.testing.assert_array_equal(res.extra["qd_measured"][1:], res.qd[:-1])  # exact velocity


# ---------------------------------------------------------------------- actuator-side faults
def test_faulty_plant_is_eq4_with_faults():
    arm = TwoLinkPlanar.paper()
    A0 = np.array([0.6, 0.6])
    change = InputScalingChange("ramp", 1.0, [0.3, 0.9], duration=2.0)
    dist = Disturbance("sine", [2.0, 1.0], 0.5)
    plant = FaultyPlant(
        AnalyticPlant(arm, A0),
        torque_limit=[5.0, 5.0],
        disturbance=dist,
        input_scaling_change=change,
    )
    assert plant.breakpoints == (1.0, 3.0)
    rng = np.random.default_rng(4)
    for t in (0.5, 1.0, 2.0, 3.5):
        q, qd, tau = rng.normal(size=2), rng.normal(size=2), rng.normal(0, 8, 2)
        A = (
            A0
            if t < 1.0
            else (A0 + (t - 1.0) / 2.0 * (np.array([0.3, 0.9]) - A0) if t < 3 else [0.3, 0.9])
        )
        rhs = (
            A * np.clip(tau, -5, 5) + np.array([2.0, 1.0]) * math.sin(math.pi * t) - arm.bias(q, qd)
        )
        np.testing.assert_allclose(
            plant.acceleration(t, q, qd, tau), np.linalg.solve(arm.mass_matrix(q), rhs), rtol=1e-12
        )
        np.testing.assert_allclose(plant.input_scaling_at(t), A, rtol=1e-15)


def test_step_change_time_is_a_breakpoint():
    change = InputScalingChange("step", 3.0, [0.3, 0.6])
    plant = FaultyPlant(
        AnalyticPlant(TwoLinkPlanar.paper(), [0.6, 0.6]), input_scaling_change=change
    )
    assert plant.breakpoints == (3.0,)
    np.testing.assert_array_equal(plant.input_scaling_at(2.999), [0.6, 0.6])
    np.testing.assert_array_equal(plant.input_scaling_at(3.0), [0.3, 0.6])


# ------------------------------------------------------------- the paper's arm, real faults
@pytest.mark.slow
def test_paper_arm_tracks_under_noise_quantisation_delay_and_torque_limits():
    # 1 kHz; 0.1 mrad and 1 mrad/s noise; 2^16-count encoders; one sample of delay; 60 N m.
    # measured (4 s): rms e = [0.0145, 0.0069] rad adaptive, [0.0205, 0.0141] non-adaptive;
    # final |e| = [1.9e-3, 3.6e-3] against [3.6e-3, 4.6e-3]; max |e| after 3 s 4.7e-3 rad.
    faults = dict(
        noise={"position": 1e-4, "velocity": 1e-3, "seed": 0},
        encoder_counts=65536,
        delay_samples=1,
        torque_limit=[60.0, 60.0],
    )
    scn = copy.deepcopy(PAPER)
    scn["simulation"]["duration"] = 4.0
    adaptive = adaptarm.simulate(_sampled(scn, 1000, **faults))
    fixed = copy.deepcopy(scn)
    fixed["controller"]["law"] = "non-adaptive"
    del fixed["controller"]["gamma"]
    non_adaptive = adaptarm.simulate(_sampled(fixed, 1000, **faults))
    for res in (adaptive, non_adaptive):
        for arr in (res.q, res.qd, res.tau, res.P_hat, res.z):
            assert np.all(np.isfinite(arr))
        assert np.abs(res.tau).max() <= 60.0
    assert np.abs(adaptive.P_hat).max() < 5.0  # bounded estimates
    assert np.abs(adaptive.e[adaptive.t >= 3.0]).max() < 1e-2  # tracks after the move
    m_a, m_n = adaptive.metrics(), non_adaptive.metrics()
    assert np.all(np.array(m_a["rms_error"]) < 0.8 * np.array(m_n["rms_error"]))
    assert np.all(np.array(m_a["final_error"]) < np.array(m_n["final_error"]))


# ------------------------------------------- the compiled loop runs every fault, as Python
EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"

#: each fault alone (paper arm values; the chain's are extended below)
FAULTS = {
    "noise": {"noise": {"position": 1e-4, "velocity": 1e-3, "seed": 3}},
    "encoder": {"encoder_counts": 4096},
    "differentiated": {"velocity": "differentiated", "encoder_counts": 65536},
    "delay": {"delay_samples": 2},
    "torque_limit": {"torque_limit": [30.0, 8.0]},
    "sine": {"disturbance": {"kind": "sine", "amplitude": [0.5, 0.25], "frequency": 0.7}},
    "constant": {"disturbance": {"kind": "constant", "amplitude": [0.5, -0.25]}},
    "step": {"input_scaling_change": {"kind": "step", "at": 0.2005, "to": [0.3, 0.9]}},
    "ramp": {
        "input_scaling_change": {"kind": "ramp", "at": 0.1, "to": [0.3, 0.9], "duration": 0.2503}
    },
    "friction": {"viscous": [0.3, 0.2], "coulomb": [0.2, 0.1], "armature": [0.05, 0.02]},
}


def _fault_case(model, fault):
    s = copy.deepcopy(PAPER)
    s["simulation"].update(
        mode="sampled", rate_hz=1000.0, substeps=2, duration=0.4, output_dt=0.002
    )
    for key in ("rtol", "atol"):  # the continuous solver's tolerances do not apply
        s["simulation"].pop(key, None)
    f = copy.deepcopy(FAULTS[fault])
    if model == "chain":
        s["robot"] = {"model": "planar-3link"}
        s["plant"]["input_scaling"] = [0.6, 0.8, 0.7]
        s["controller"] = {"K": 3.0, "Ki": 1.0, "gamma": 0.5}
        s["trajectory"] = {"kind": "cubic", "q0": [0.0] * 3, "qf": [0.5, 1.0, -0.5], "tf": 1.0}
        for key in ("torque_limit", "viscous", "coulomb", "armature"):
            if key in f:
                f[key] = f[key] + [0.1 if key != "torque_limit" else 2.0]
        if "disturbance" in f:
            f["disturbance"]["amplitude"] += [0.1]
        if "input_scaling_change" in f:
            f["input_scaling_change"]["to"] = [0.3, 0.9, 0.5]
    s["plant"].update(f)
    return s


def _assert_same_result(a, b, tol=1e-12):
    """Every array of two Results within ``tol`` of their scale; every other field equal but the
    engine's name and its count of evaluations."""
    import dataclasses

    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            scale = max(1.0, float(np.nanmax(np.abs(x)))) if x.size else 1.0
            np.testing.assert_allclose(y, x, rtol=0, atol=tol * scale, err_msg=f.name)
        elif f.name == "extra":
            assert x.keys() == y.keys()
            for k in x:
                xa, ya = np.asarray(x[k]), np.asarray(y[k])
                if xa.dtype.kind == "f":
                    scale = max(1.0, float(np.nanmax(np.abs(xa)))) if xa.size else 1.0
                    np.testing.assert_allclose(ya, xa, rtol=0, atol=tol * scale, err_msg=k)
                else:
                    np.testing.assert_array_equal(ya, xa, err_msg=k)
        elif f.name == "solver":
            drop = ("engine", "nfev")
            assert {k: v for k, v in x.items() if k not in drop} == {
                k: v for k, v in y.items() if k not in drop
            }
        elif f.name != "scenario":
            assert x == y, f.name


def _both_engines(scn):
    py, comp = copy.deepcopy(scn), copy.deepcopy(scn)
    py["simulation"]["engine"] = "python"
    comp["simulation"]["engine"] = "compiled"
    a, b = adaptarm.simulate(py), adaptarm.simulate(comp)
    assert (a.solver["engine"], b.solver["engine"]) == ("python", "compiled")
    return a, b


@pytest.mark.parametrize("model", ["paper", "chain"])
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_compiled_loop_runs_each_fault_as_the_python_loop(model, fault):
    a, b = _both_engines(_fault_case(model, fault))
    _assert_same_result(a, b)


def test_compiled_loop_runs_the_real_robot_example_as_the_python_loop():
    # every fault at once, sigma-modification; its step of A moved inside the 1.5 s
    raw = __import__("adaptarm.scenario", fromlist=["read_toml"]).read_toml(
        EXAMPLES / "real_robot.toml"
    )
    raw["simulation"]["duration"] = 1.5
    raw["plant"]["input_scaling_change"]["at"] = 0.75
    a, b = _both_engines(raw)
    _assert_same_result(a, b)
    assert np.any(np.abs(a.tau) == 60.0) or np.abs(a.tau).max() < 60.0
    np.testing.assert_array_equal(b.extra["q_measured"], a.extra["q_measured"])  # same noise
    raw["plant"].update(
        velocity="differentiated",
        input_scaling_change={"kind": "ramp", "at": 0.5, "to": [0.3, 0.6], "duration": 0.8},
    )
    raw["plant"]["noise"]["velocity"] = 0.0
    _assert_same_result(*_both_engines(raw))


def test_compiled_loop_measures_as_the_sensor_class():
    # the compiled loop draws the same noise as Sensor.measure: the measured velocity minus the
    # true one a sample earlier (one sample of delay) is the same noise sequence in both
    scn = _fault_case("paper", "noise")
    scn["plant"].update(encoder_counts=65536, delay_samples=1)
    scn["simulation"]["output_dt"] = 0.001
    a, b = _both_engines(scn)
    noise_a = a.extra["qd_measured"][1:] - a.qd[:-1]
    noise_b = b.extra["qd_measured"][1:] - b.qd[:-1]
    assert 0.8e-3 < noise_a.std() < 1.2e-3
    np.testing.assert_allclose(noise_b, noise_a, rtol=0, atol=1e-14)
    other = copy.deepcopy(scn)
    other["plant"]["noise"]["seed"] = 4
    c = adaptarm.simulate(dict(other, simulation=dict(other["simulation"], engine="compiled")))
    assert np.abs(c.extra["qd_measured"][1:] - c.qd[:-1] - noise_a).max() > 1e-3


def test_a_run_with_the_seed_of_one_before_copies_its_noise(monkeypatch):
    """The noise of a run drawn up front is kept for the next run with the same seed and
    length: the same numbers as a fresh draw, in arrays of each run's own; another seed or
    length draws anew."""
    from adaptarm.plants import faults
    from adaptarm.plants import kernels as PK

    monkeypatch.setattr(faults, "_NOISE", faults.Recent(faults.NOISE_KEPT_BYTES))
    s = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=11)
    first = s.arrays(999)
    drawn = []
    real = PK.draw_noise
    monkeypatch.setattr(
        PK, "draw_noise", lambda rng, rows, *a: drawn.append(rows) or real(rng, rows, *a)
    )
    again = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=11).arrays(999)
    assert drawn == [0]  # (the new sensor's reset draws nothing; no noise drawn for the run)
    fresh = PK.draw_noise(np.random.default_rng(11), 1000, 2, True, True)
    for a, b, c in zip((first.Zq, first.Zqd), (again.Zq, again.Zqd), fresh, strict=True):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)
        assert a.flags.writeable and b.flags.writeable and not np.shares_memory(a, b)
    first.Zq[:] = 0.0  # one run's arrays are its own
    third = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=11).arrays(999)
    np.testing.assert_array_equal(third.Zq, fresh[0])
    drawn.clear()
    other = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=12).arrays(999)
    longer = Sensor(2, 1e-3, position_noise=1e-4, velocity_noise=1e-3, seed=11).arrays(1999)
    assert 1000 in drawn and 2000 in drawn
    assert np.abs(other.Zq - fresh[0]).max() > 0.1
    np.testing.assert_array_equal(longer.Zq[:1000], fresh[0])
