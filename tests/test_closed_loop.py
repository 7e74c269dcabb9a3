"""Closed-loop theory on the paper's arm: Lyapunov balance (A1)-(A4), the paper's comparison,
parameter convergence to M(A_hat A^-1) P (Eq. 24), and computed torque (Eq. 14)."""

import numpy as np
import pytest
import scipy.integrate

import adaptarm
from adaptarm.analysis import dissipation
from adaptarm.paper import paper_scenarios
from adaptarm.scenario import build


@pytest.fixture(scope="module")
def paper_runs():
    return {k: adaptarm.simulate(s) for k, s in paper_scenarios().items()}


def _scenario(**changes):
    d = paper_scenarios()["adaptive"].to_dict()
    for path, value in changes.items():
        sec, key = path.split("__")
        d[sec][key] = value
    return d


def test_lyapunov_never_rises_and_balances_dissipation():
    d = _scenario(simulation__rtol=1e-10, simulation__atol=1e-12, simulation__duration=3.0)
    res = adaptarm.simulate(d)
    ctrl = build(adaptarm.load_scenario(d)).controller
    V = res.V
    assert np.all(np.isfinite(V))
    # V' = -r^T A A_hat^-1 K r <= 0 (A2)-(A4): no rise beyond integration noise
    assert np.diff(V).max() <= 1e-8 * V[0]
    W = dissipation(ctrl, res.input_scaling, res.t, res.r)
    balance = (V[0] - V[-1]) - W[-1]
    assert abs(balance) <= 1e-5 * W[-1]
    assert W[-1] > 0.03 * V[0]  # the run dissipates a real share of V(0): the check has teeth


def test_lyapunov_balance_with_general_filter():
    # H(s) = (s + 3)/((s + 2)(s + 5)): H^-1 = s + 4 - 2/(s + 3), one filter state per joint
    filt = {"num": [[1.0, 3.0], [1.0, 3.0]], "den": [[1.0, 7.0, 10.0], [1.0, 7.0, 10.0]]}
    d = _scenario(
        controller__filter=filt,
        simulation__rtol=1e-10,
        simulation__atol=1e-12,
        simulation__duration=2.0,
    )
    res = adaptarm.simulate(d)
    ctrl = build(adaptarm.load_scenario(d)).controller
    assert ctrl.filter.order == 2
    W = dissipation(ctrl, res.input_scaling, res.t, res.r)
    assert abs((res.V[0] - res.V[-1]) - W[-1]) <= 1e-5 * W[-1]
    assert np.abs(res.e[-1]).max() < 0.25 * np.abs(res.e).max()  # stable, still tracking


def test_adaptive_beats_non_adaptive_on_paper_scenario(paper_runs):
    a = paper_runs["adaptive"].metrics()
    n = paper_runs["non_adaptive"].metrics()
    assert all(x < y for x, y in zip(a["rms_error"], n["rms_error"], strict=True))
    assert all(x < y for x, y in zip(a["final_error"], n["final_error"], strict=True))
    P_hat = paper_runs["adaptive"].P_hat
    assert np.all(np.isfinite(P_hat)) and np.abs(P_hat).max() < 10.0
    # non-adaptive: estimate frozen at P_hat(0)
    np.testing.assert_array_equal(
        paper_runs["non_adaptive"].P_hat[-1], paper_runs["non_adaptive"].P_hat[0]
    )


def test_result_signals_are_consistent(paper_runs):
    res = paper_runs["adaptive"]
    np.testing.assert_allclose(res.e, res.q_d - res.q, atol=1e-15)
    np.testing.assert_allclose(res.r, (res.qd_d - res.qd) + 5.0 * res.e, atol=1e-12)
    # z is the integral of r
    z_num = scipy.integrate.cumulative_simpson(res.r, x=res.t, axis=0, initial=0.0)
    np.testing.assert_allclose(res.z, z_num, rtol=0, atol=1e-6)
    assert res.scenario["controller"]["law"] == "adaptive"
    assert res.version == adaptarm.__version__


@pytest.mark.slow
def test_estimates_converge_to_scaled_truth_under_persistent_excitation():
    """Eq. (24): P_hat -> M(A_hat A^-1) P, each block p_i scaled by ahat_i / a_i, not P."""
    d = _scenario(
        plant__input_scaling=[0.6, 0.8],
        controller__Ki=[0.0, 0.0],
        controller__gamma=[5.0, 5.0, 5.0, 30.0, 30.0, 5.0, 5.0, 30.0],
        simulation__duration=60.0,
        simulation__output_dt=0.01,
        simulation__rtol=1e-7,
        simulation__atol=1e-9,
    )
    d["trajectory"] = {
        "kind": "sines",
        "offset": [0.5, 1.0],
        "amplitude": [[1.0, 0.5], [1.0, 0.6]],
        "frequency": [[0.23, 0.71], [0.37, 0.93]],
    }
    res = adaptarm.simulate(d)
    target = res.target_parameters
    np.testing.assert_allclose(target[:5], res.true_parameters[:5] / 0.6)
    np.testing.assert_allclose(target[5:], res.true_parameters[5:] / 0.8)
    dist = np.linalg.norm(res.P_hat - target, axis=1)
    dist_true = np.linalg.norm(res.P_hat - res.true_parameters, axis=1)
    windows = [dist[(res.t >= a) & (res.t < a + 10)].mean() for a in (10, 30, 50)]
    assert windows[0] > windows[1] > windows[2]  # shrinking
    assert dist[-1] < 0.3 * dist_true[-1]  # far nearer M(A_hat A^-1) P than P
    assert dist[-1] < 0.25 * dist[np.searchsorted(res.t, 10.0)]
    assert np.abs(res.e[res.t > 50]).max() < 5e-3


def _ct(A, A_hat, duration=3.0):
    d = _scenario(plant__input_scaling=A, simulation__duration=duration)
    d["controller"] = {
        "law": "computed-torque",
        "input_scaling_estimate": A_hat,
        "Kp": [100.0, 100.0],
        "Kv": [20.0, 20.0],
    }
    return adaptarm.simulate(d)


def test_computed_torque_tracks_when_A_hat_equals_A():
    res = _ct([0.6, 0.6], [0.6, 0.6])
    # exact model: error dynamics e'' + Kv e' + Kp e = 0 from e(0) = 0: tracking to solver accuracy
    assert np.abs(res.e).max() < 1e-6


def test_computed_torque_with_wrong_A_hat_leaves_steady_error_that_adaptive_removes():
    ct = _ct([0.6, 0.6], [1.0, 1.0], duration=5.0)
    # with A A_hat^-1 = 0.6 I the law delivers 60 % of the gravity torque at rest: a steady offset
    # e = (1/0.6 - 1) Kp^-1 D^-1 G... nonzero and settled
    final = np.abs(ct.e[-1])
    assert final.max() > 1e-3
    assert np.abs(ct.e[-1] - ct.e[-500]).max() < 1e-5  # settled, not converging
    ad = adaptarm.simulate(_scenario(simulation__duration=5.0))
    assert np.abs(ad.e[-1]).max() < final.max()
