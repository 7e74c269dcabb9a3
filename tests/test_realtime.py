"""The real-time controller: it is the sampled-data engine's controller, its guard leaves the
state untouched, checkpoints resume exactly, and it drives an independent engine (MuJoCo)."""

import copy
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.errors import AdaptarmError
from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.plants.faults import FaultyPlant, InputScalingChange
from adaptarm.realtime import Controller, ControllerFault, ControllerState, MeasurementError
from adaptarm.simulation.sampled import rk4_hold, simulate_sampled
from adaptarm.trajectories import Cubic

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]
ROOT = Path(__file__).resolve().parents[1]

SCENARIO = {
    "plant": {"input_scaling": [0.6, 0.6], "torque_limit": [25.0, 25.0]},
    "controller": {
        "K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 5.0, "initial_parameters": P_HAT0,
        "robust": {"kind": "projection", "lower": [0.5, 0.2, 0.2, 2.0, 0.5, 0.2, 0.2, 0.5],
                   "upper": [2.5, 1.2, 1.0, 4.0, 2.0, 1.2, 1.0, 2.0]},
        "anti_windup": "conditional",
    },
    "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {"duration": 1.5, "mode": "sampled", "rate_hz": 1000.0, "substeps": 1, "output_dt": 1e-3},
}


def _drive(ctrl, plant, rate, n_steps, y0, substeps=1, start=0):
    """A user's loop: measure, step, hold tau over the period (RK4 substeps)."""
    h = 1.0 / rate
    y = np.array(y0, float)
    taus, P_hats = [], []
    n = plant.dof
    for k in range(start, start + n_steps):
        tau = ctrl.step(k * h, y[:n], y[n:])
        taus.append(tau.copy())
        P_hats.append(ctrl.P_hat)
        y = rk4_hold(plant, k * h, (k + 1) * h, y, tau, substeps)
    return np.array(taus), np.array(P_hats), y


def test_realtime_controller_is_the_sampled_engine_controller():
    res = adaptarm.simulate(SCENARIO)          # projection, anti-windup, torque limit active
    assert np.abs(res.tau).max() == pytest.approx(25.0)
    ctrl = Controller.from_scenario(SCENARIO)
    plant = adaptarm.scenario.build_plant(adaptarm.load_scenario(SCENARIO), TwoLinkPlanar.paper())
    taus, P_hats, _ = _drive(ctrl, plant, 1000.0, res.t.size, np.zeros(4))
    np.testing.assert_allclose(taus, res.tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P_hats, res.P_hat, rtol=0, atol=1e-12)


def _ctrl():
    return Controller.from_scenario(SCENARIO)


@pytest.mark.parametrize(
    "q, qd",
    [
        ([np.nan, 0.0], [0.0, 0.0]),
        ([0.0, 0.0], [np.inf, 0.0]),
        ([0.0, -np.inf], [0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0]),
        ([0.0], [0.0, 0.0]),
        ([0.0, 0.0], [0.0]),
        (0.0, [0.0, 0.0]),
        (["a", 0.0], [0.0, 0.0]),
    ],
)
def test_bad_measurement_raises_and_leaves_the_state_untouched(q, qd):
    ctrl, twin = _ctrl(), _ctrl()
    y = np.array([0.01, -0.02, 0.3, 0.1])
    for k in range(5):
        ctrl.step(k * 1e-3, y[:2], y[2:])
        twin.step(k * 1e-3, y[:2], y[2:])
    before = ctrl.state()
    with pytest.raises(MeasurementError) as info:
        ctrl.step(5e-3, q, qd)
    assert isinstance(info.value, ValueError) and "\n" not in str(info.value)
    after = ctrl.state()
    assert after.t == before.t
    np.testing.assert_array_equal(after.x, before.x)
    np.testing.assert_array_equal(after.dx, before.dx)
    # the next valid step gives the same torque as if the bad call had never happened
    np.testing.assert_array_equal(ctrl.step(5e-3, y[:2], y[2:]), twin.step(5e-3, y[:2], y[2:]))


def test_time_going_backwards_or_nan_is_a_measurement_error():
    ctrl = _ctrl()
    ctrl.step(0.0, [0, 0], [0, 0])
    ctrl.step(0.004, [0, 0], [0, 0])
    for t in (0.002, math.nan, math.inf):
        with pytest.raises(MeasurementError):
            ctrl.step(t, [0, 0], [0, 0])
    assert ctrl.t == 0.004


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_non_finite_torque_is_never_returned():
    # no torque limit, so the huge command reaches the finiteness check: a plausible
    # measurement (1e3 rad), a legal but enormous gain, an overflowing law
    ctrl = Controller(TwoLinkPlanar.paper(), Cubic([0, 0], [1.0, 2.0], 1.0), K=1e306, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0)
    ctrl.step(0.0, [0.0, 0.0], [0.0, 0.0])
    before = ctrl.state()
    with pytest.raises(ControllerFault):
        ctrl.step(1e-3, [1e3, 0.0], [-1e3, 0.0])
    np.testing.assert_array_equal(ctrl.state().x, before.x)
    assert ctrl.t == before.t
    assert np.all(np.isfinite(ctrl.step(1e-3, [0.0, 0.0], [0.0, 0.0])))


def test_checkpoint_and_resume_are_exact():
    plant = adaptarm.scenario.build_plant(adaptarm.load_scenario(SCENARIO), TwoLinkPlanar.paper())
    ctrl = _ctrl()
    _, _, y = _drive(ctrl, plant, 1000.0, 300, np.zeros(4))
    saved = json.loads(json.dumps(ctrl.state().to_dict()))        # through a file, say
    taus_a, P_a, _ = _drive(ctrl, plant, 1000.0, 200, y, start=300)
    resumed = _ctrl()
    resumed.restore(ControllerState.from_dict(saved))
    taus_b, P_b, _ = _drive(resumed, plant, 1000.0, 200, y, start=300)
    np.testing.assert_array_equal(taus_a, taus_b)
    np.testing.assert_array_equal(P_a, P_b)
    resumed.reset()
    assert resumed.t is None
    np.testing.assert_array_equal(resumed.P_hat, P_HAT0)
    with pytest.raises(AdaptarmError):
        resumed.restore(ControllerState(0.0, np.zeros(3), np.zeros(3)))


def test_controller_from_python_arguments_and_from_toml(tmp_path):
    arm = TwoLinkPlanar.paper()
    traj = Cubic([0, 0], [1.0, 2.0], 1.0)
    a = Controller(arm, traj, K=20.0, Ki=5.0, Gamma=0.5, P_hat0=P_HAT0)
    toml = tmp_path / "s.toml"
    toml.write_text(
        "[plant]\ninput_scaling = [0.6, 0.6]\n[controller]\nK = 20.0\nKi = 5.0\ngamma = 0.5\n"
        f"initial_parameters = {P_HAT0}\n[trajectory]\nqf = [1.0, 2.0]\ntf = 1.0\n"
    )
    b = Controller.from_scenario(toml)
    for k in range(50):
        q, qd = [0.01 * k, 0.02 * k], [0.1, -0.1]
        np.testing.assert_array_equal(a.step(k * 1e-3, q, qd), b.step(k * 1e-3, q, qd))
    assert a.ratio_estimate().shape == (2,)
    assert a.drifted(1e9).tolist() == [False, False]


def _load_example():
    spec = importlib.util.spec_from_file_location("realtime_loop", ROOT / "examples" / "realtime_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_mujoco_loop_agrees_with_the_analytic_sampled_engine():
    # independent engine: MuJoCo (MJCF of the paper's arm, gear = a_i, a_1 halved at 0.5 s)
    # against the analytic plant under simulate_sampled; measured max |dq| about 1e-13 rad
    ex = _load_example()
    out = ex.run(1.0, 1000.0, 4, step_at=0.5, step_to=(0.3, 0.6), output_every=1)
    arm = TwoLinkPlanar.paper()
    traj = ex.exciting_trajectory()
    plant = FaultyPlant(AnalyticPlant(arm, [0.6, 0.6]),
                        input_scaling_change=InputScalingChange("step", 0.5, [0.3, 0.6]))
    law = Controller(arm, traj, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=ex.P_HAT0).law
    res = simulate_sampled(plant, law, traj, duration=1.0, rate_hz=1000.0, substeps=4,
                           initial_qd=traj(0.0).qd_d)
    np.testing.assert_allclose(out["q"], res.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["tau"], res.tau, rtol=0, atol=1e-7)
    np.testing.assert_allclose(out["P_hat"], res.P_hat, rtol=0, atol=1e-9)
