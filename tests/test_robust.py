"""Robust adaptation: each modification of Eq. (23) against its formula, parameter drift of the
plain law under a bounded disturbance (200 s, sampled) against sigma-modification and
projection, and anti-windup of the integral term under torque saturation."""

import copy

import numpy as np
import pytest

import adaptarm
from adaptarm.control import AdaptiveController, Reference
from adaptarm.control.robust import BoxProjection, DeadZone, EModification, SigmaModification
from adaptarm.errors import ModelError
from adaptarm.models import TwoLinkPlanar

P_HAT0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])
LOWER = [0.5, 0.1, 0.1, 1.0, 0.3, 0.1, 0.1, 0.3]
UPPER = [4.0, 2.0, 2.0, 8.0, 3.0, 2.0, 2.0, 3.0]


def _state(rng, ctrl):
    x = ctrl.initial_state()
    x[ctrl.slice_z] = rng.normal(size=2)
    x[ctrl.slice_P_hat] = P_HAT0 + rng.normal(0, 0.3, 8)
    q, qd = rng.normal(size=2), rng.normal(size=2)
    ref = Reference(rng.normal(size=2), rng.normal(size=2), rng.normal(size=2))
    return q, qd, ref, x


@pytest.mark.parametrize(
    "robust, leak",
    [
        (None, lambda r, P: 0.0),
        (SigmaModification(0.3), lambda r, P: 0.3 * (P - P_HAT0)),
        (EModification(0.2), lambda r, P: 0.2 * np.linalg.norm(r) * (P - P_HAT0)),
    ],
)
def test_leakage_laws_match_their_formulas(robust, leak):
    arm = TwoLinkPlanar.paper()
    gamma = np.linspace(0.5, 2.0, 8)
    ctrl = AdaptiveController(arm, K=20.0, Ki=5.0, Gamma=gamma, P_hat0=P_HAT0, robust=robust)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, qd, ref, x = _state(rng, ctrl)
        sig = ctrl.signals(q, qd, ref, x)
        Psi = arm.regressor(q, qd, sig.qr_d, sig.qr_dd)
        P = x[ctrl.slice_P_hat]
        _, dx = ctrl.evaluate(0.0, q, qd, ref, x)
        expected = gamma * (Psi.T @ sig.r - leak(sig.r, P))  # Gamma (Psi^T r - l)
        np.testing.assert_allclose(dx[ctrl.slice_P_hat], expected, rtol=1e-12, atol=1e-12)


def test_dead_zone_stops_adaptation_inside_and_shifts_outside():
    dz = DeadZone([0.1, 0.2])
    np.testing.assert_array_equal(dz.adaptation_error(np.array([0.05, -0.19])), [0.0, 0.0])
    np.testing.assert_allclose(dz.adaptation_error(np.array([0.3, -0.5])), [0.2, -0.3])
    arm = TwoLinkPlanar.paper()
    ctrl = AdaptiveController(arm, K=20.0, Gamma=1.0, P_hat0=P_HAT0, robust=DeadZone([1e3, 1e3]))
    q, qd, ref, x = _state(np.random.default_rng(1), ctrl)
    assert np.all(ctrl.evaluate(0.0, q, qd, ref, x)[1][ctrl.slice_P_hat] == 0.0)


def test_projection_operator_stops_only_outward_motion():
    box = BoxProjection(LOWER, UPPER)
    P = np.array(UPPER, float)
    P[1] = LOWER[1]
    P[2] = 1.0  # inside
    rate = np.array([1.0, -1.0, 3.0, -2.0, 1.0, 1.0, 1.0, 1.0])
    out = box.project_rate(P, rate)
    # at upper and moving up -> 0; at lower and moving down -> 0; inside or inward unchanged
    np.testing.assert_array_equal(out, [0.0, 0.0, 3.0, -2.0, 0.0, 0.0, 0.0, 0.0])
    P2 = np.array(UPPER) + 1.0
    box.project(P2)
    np.testing.assert_array_equal(P2, UPPER)
    with pytest.raises(ModelError, match="outside the projection box"):
        AdaptiveController(TwoLinkPlanar.paper(), K=20.0, P_hat0=np.array(UPPER) + 0.1, robust=box)
    with pytest.raises(ModelError, match="diagonal gamma"):
        AdaptiveController(
            TwoLinkPlanar.paper(),
            K=20.0,
            P_hat0=P_HAT0,
            robust=box,
            Gamma=np.eye(8) + np.pad(0.01 * (np.ones((5, 5)) - np.eye(5)), (0, 3)),
        )


def test_continuous_projection_keeps_the_box():
    scn = {
        "plant": {"input_scaling": [0.6, 0.6]},
        "controller": {
            "K": [20.0, 20.0],
            "gamma": 5.0,
            "initial_parameters": list(P_HAT0),
            "robust": {
                "kind": "projection",
                "lower": [1.9, 0.9, 0.4, 2.9, 1.5, 0.9, 0.4, 1.5],
                "upper": [2.1, 1.1, 0.6, 3.1, 1.7, 1.1, 0.6, 1.7],
            },
        },
        "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
        "simulation": {"duration": 2.0, "output_dt": 0.005, "rtol": 1e-8, "atol": 1e-10},
    }
    res = adaptarm.simulate(scn)
    box = scn["controller"]["robust"]
    lo, hi = np.array(box["lower"]), np.array(box["upper"])
    assert np.all(res.P_hat >= lo - 1e-6) and np.all(res.P_hat <= hi + 1e-6)
    # it binds
    assert np.any(np.isclose(res.P_hat, hi, atol=1e-6) | np.isclose(res.P_hat, lo, atol=1e-6))


# ------------------------------------------------------------------ drift over a long run
DRIFT = {
    "plant": {
        "input_scaling": [0.6, 0.6],
        "disturbance": {"kind": "sine", "amplitude": [2.0, 1.0], "frequency": 0.5},
    },
    "controller": {
        "K": [20.0, 20.0],
        "Ki": [5.0, 5.0],
        "gamma": 5.0,
        "initial_parameters": list(P_HAT0),
    },
    # regulation: no persistent excitation, the classical setting of parameter drift
    "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [0.5, 1.0], "tf": 1.0},
    # 250 Hz and one RK4 substep keep 200 s of simulated time to about 8 s per run
    "simulation": {"duration": 200.0, "mode": "sampled", "rate_hz": 250.0, "substeps": 1},
}


def _drift_run(robust, output_dt=0.02):
    s = copy.deepcopy(DRIFT)
    s["simulation"]["output_dt"] = output_dt
    if robust is not None:
        s["controller"]["robust"] = robust
    res = adaptarm.simulate(s)
    dist = np.linalg.norm(res.P_hat - P_HAT0, axis=1)
    at = {T: dist[np.searchsorted(res.t, T)] for T in (50.0, 100.0, 150.0, 200.0)}
    return res, dist, at


@pytest.mark.slow
def test_plain_gradient_adaptation_drifts_under_a_bounded_disturbance():
    # measured |P_hat - P_hat0| = 4.8, 6.9, 8.4, 9.7 at 50, 100, 150, 200 s: still growing
    res, dist, at = _drift_run(None)
    assert at[100.0] > at[50.0] + 1.0
    assert at[150.0] > at[100.0] + 0.8
    assert at[200.0] > at[150.0] + 0.6
    assert np.all(np.diff(dist[res.t >= 20.0][::100]) > 0)  # monotone, once per 2 s period
    assert np.all(np.isfinite(res.q)) and np.abs(res.e[res.t > 100]).max() < 0.05


@pytest.mark.slow
@pytest.mark.parametrize(
    "robust, bound",
    [
        # measured |P_hat - P_hat0|: at most 1.01 (during the move), 0.405 from 50 s on
        ({"kind": "sigma", "sigma": 0.1}, 1.5),
        # measured: at most 1.06, 0.590 from 50 s on
        ({"kind": "e-mod", "nu": 0.5}, 1.5),
        # a dead zone wider than the disturbance's |r| (max 0.16 rad/s here) stops adaptation:
        # measured 0.337 from 50 s on (a width of 0.1 still drifts: 1.8, 2.1, 2.4, 2.5)
        ({"kind": "deadzone", "width": 0.2}, 1.0),
    ],
    ids=["sigma", "e-mod", "deadzone"],
)
def test_robust_modifications_keep_the_estimate_bounded(robust, bound):
    res, dist, at = _drift_run(robust)
    assert dist.max() < bound
    assert dist[res.t >= 100.0].max() <= dist[res.t < 100.0].max()
    assert abs(at[200.0] - at[100.0]) < 0.01
    assert np.abs(res.e[res.t > 100]).max() < 0.05


@pytest.mark.slow
def test_projection_keeps_the_estimate_in_its_box_at_every_sample():
    res, dist, at = _drift_run(
        {"kind": "projection", "lower": LOWER, "upper": UPPER}, output_dt=0.004
    )
    assert res.t.size == 200 * 250 + 1  # every sample is in the result
    assert np.all(res.P_hat >= LOWER) and np.all(res.P_hat <= UPPER)
    # the box is active: the estimate reaches the (smooth projection's) boundary layer
    width = np.array(UPPER) - np.array(LOWER)
    assert np.any(res.P_hat >= np.array(UPPER) - 1e-3 * width)
    assert np.abs(res.e[res.t > 100]).max() < 0.05


# --------------------------------------------------------------------------- anti-windup
def test_conditional_integration_rule():
    arm = TwoLinkPlanar.paper()
    ctrl = AdaptiveController(
        arm,
        K=20.0,
        Ki=10.0,
        Gamma=1.0,
        P_hat0=P_HAT0,
        torque_limit=[1.0, 1.0],
        anti_windup="conditional",
    )
    x = ctrl.initial_state()
    ref = Reference(np.array([1.0, -1.0]), np.zeros(2), np.zeros(2))
    tau, dx = ctrl.evaluate(0.0, np.zeros(2), np.zeros(2), ref, x)
    # both joints saturate and r pushes tau further out: integration stops there only
    sig = ctrl.signals(np.zeros(2), np.zeros(2), ref, x)
    wind = (np.abs(tau) > 1.0) & (sig.r * tau > 0)
    assert wind.any()
    np.testing.assert_array_equal(dx[ctrl.slice_z], np.where(wind, 0.0, sig.r))
    with pytest.raises(ModelError, match="torque limit"):
        AdaptiveController(arm, K=20.0, Ki=1.0, P_hat0=P_HAT0, anti_windup="conditional")


def test_anti_windup_reduces_overshoot_after_saturation():
    # 20 / 8 N m limits on the paper's move (in 0.5 s) with Ki = 20: measured overshoot
    # [0.394, 0.197] rad without, [0.160, 0.124] with conditional integration; max |z|
    # [4.72, 1.94] against [1.81, 1.23]
    base = {
        "plant": {"input_scaling": [0.6, 0.6], "torque_limit": [20.0, 8.0]},
        "controller": {
            "K": [20.0, 20.0],
            "Ki": [20.0, 20.0],
            "gamma": 0.5,
            "initial_parameters": list(P_HAT0),
        },
        "trajectory": {"qf": [1.0, 2.0], "tf": 0.5},
        "simulation": {
            "duration": 4.0,
            "mode": "sampled",
            "rate_hz": 500.0,
            "substeps": 1,
            "output_dt": 0.01,
        },
    }
    out = {}
    for aw in ("none", "conditional"):
        s = copy.deepcopy(base)
        s["controller"]["anti_windup"] = aw
        res = adaptarm.simulate(s)
        assert np.all(np.abs(res.tau) <= np.array([20.0, 8.0]))
        out[aw] = ((res.q - [1.0, 2.0])[res.t > 0.5].max(axis=0), np.abs(res.z).max(axis=0))
    assert np.all(out["conditional"][0] < 0.75 * out["none"][0])
    assert np.all(out["conditional"][1] < 0.75 * out["none"][1])
