"""Input-scaling drift monitor: exact on the limit of Eq. (24), follows a step of a_1 on a
persistently exciting trajectory, ignores a common step of every a_i, and reports in metrics."""

import copy

import numpy as np
import pytest
from matplotlib.figure import Figure

import adaptarm
from adaptarm.analysis.drift import (
    attach_drift_monitor,
    input_scaling_estimate,
    plot_drift,
    ratio_estimate,
    shared_pairs,
)
from adaptarm.models import TwoLinkPlanar
from adaptarm.models.base import RobotModel
from adaptarm.simulation.summary import drift_summary

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]


def test_two_link_shared_parameters_are_the_duplicates():
    arm = TwoLinkPlanar.paper()
    assert arm.shared_parameters == ((1, 5), (2, 6), (4, 7))
    for j, k in arm.shared_parameters:
        assert arm.parameters[j] == arm.parameters[k]
    assert shared_pairs(arm) == [(1, 5, 0, 1), (2, 6, 0, 1), (4, 7, 0, 1)]


@pytest.mark.parametrize("seed", range(5))
def test_estimates_are_exact_at_the_limit_of_eq24(seed):
    # P_hat = M(A_hat A^-1) P, Eq. (24): the monitor must return A's ratios and, given P, A
    rng = np.random.default_rng(seed)
    arm = TwoLinkPlanar.paper()
    A = rng.uniform(0.2, 2.0, 2)
    A_hat = rng.uniform(0.5, 1.5, 2)
    P_hat = arm.parameters * arm.block_scaling(A_hat / A)
    np.testing.assert_allclose(ratio_estimate(P_hat, arm, A_hat), A / A[0], rtol=1e-12)
    np.testing.assert_allclose(
        input_scaling_estimate(P_hat, arm, A_hat, arm.parameters)[0], A, rtol=1e-12
    )


class _ThreeJointChain(RobotModel):
    """A synthetic structure only (blocks and shared copies) for the graph least squares:
    row 1 shares with row 2, row 2 with row 3; rows 1 and 3 are linked only through row 2."""

    dof = 3
    blocks = (slice(0, 2), slice(2, 5), slice(5, 7))
    parameters = np.array([1.0, 2.0, 2.0, 3.0, 0.7, 3.0, 0.5])
    shared_parameters = ((1, 2), (3, 5))

    def mass_matrix(self, q):
        raise NotImplementedError

    def coriolis_matrix(self, q, qd):
        raise NotImplementedError

    def gravity(self, q):
        raise NotImplementedError

    def regressor(self, q, qd, qr_d, qr_dd):
        raise NotImplementedError


def test_ratio_chains_through_rows_and_marks_unlinked_joints():
    m = _ThreeJointChain()
    A = np.array([0.5, 1.5, 0.8])
    P_hat = m.parameters * m.block_scaling(1.0 / A)
    np.testing.assert_allclose(ratio_estimate(P_hat, m, 1.0), A / A[0], rtol=1e-12)
    bad = P_hat.copy()
    bad[5] = -bad[5]  # the row-2/row-3 copies disagree in sign: joint 3 is unknown
    est = ratio_estimate(bad, m, 1.0)
    assert est[1] == pytest.approx(A[1] / A[0]) and np.isnan(est[2])


BASE = {
    "plant": {"input_scaling": [0.6, 0.6]},
    # plain Slotine-Li (Ki = 0): the integral of r slows the gravity copies (see the drift
    # study in the docs)
    "controller": {"K": [20.0, 20.0], "Ki": [0.0, 0.0], "gamma": 5.0, "initial_parameters": P_HAT0},
    "trajectory": {
        "kind": "sines",
        "offset": [0.3, 0.8],
        "amplitude": [[0.8, 0.4], [0.7, 0.4]],
        "frequency": [[0.25, 0.6], [0.35, 0.8]],
    },
    "simulation": {
        "duration": 150.0,
        "mode": "sampled",
        "rate_hz": 250.0,
        "substeps": 1,
        "output_dt": 0.02,
    },
    "drift_monitor": {"tolerance": 0.2},
}


def _step_run(to):
    s = copy.deepcopy(BASE)
    s["plant"]["input_scaling_change"] = {"kind": "step", "at": 50.0, "to": to}
    return adaptarm.simulate(s)


def _rms_window(res, a, b):
    m = (res.t > a) & (res.t <= b)
    return float(np.sqrt(np.mean(res.e[m] ** 2)))


@pytest.mark.slow
def test_step_of_a1_alone_is_recovered_and_detected():
    # a_1: 0.6 -> 0.3 at 50 s, a_2 unchanged, so a_2 / a_1: 1 -> 2. Gamma = 5 I, 250 Hz.
    res = _step_run([0.3, 0.6])
    R = res.extra["drift_ratio"][:, 1]
    # the trajectory repeats every 20 s, so errors are compared over 20 s windows. Measured rms
    # e: 1.92e-3 rad on [30, 50] s before the step; after it 1.04e-2 on [50, 70], 2.9e-3 on
    # [80, 100], 1.37e-3 on [100, 120], 8.2e-4 on [130, 150]: recovered within 70 s.
    pre = _rms_window(res, 30.0, 50.0)
    assert _rms_window(res, 50.0, 70.0) > 3 * pre  # the step does disturb it
    assert _rms_window(res, 100.0, 120.0) < 0.85 * pre
    assert _rms_window(res, 130.0, 150.0) < 0.6 * pre
    # before the step the estimate is near 1 (measured 0.90); 100 s after it, within 20 % of
    # the new ratio 2 (measured 2.00)
    assert R[np.searchsorted(res.t, 49.9)] == pytest.approx(1.0, rel=0.2)
    assert R[-1] == pytest.approx(2.0, rel=0.2)
    m = res.metrics()["drift_monitor"]
    assert m["ratio_estimate"][1] == pytest.approx(R[-1])
    assert m["true_ratio"] == [1.0, 2.0]
    assert m["flagged"] == [False, True]
    assert 50.0 < m["flagged_since"][1] < 100.0  # measured 64.1 s


@pytest.mark.slow
def test_common_step_of_every_gain_leaves_the_ratio():
    # a_1 = a_2: 0.6 -> 0.3 at 50 s; the ratio stays near 1 (measured 1.000 at 150 s, within
    # [0.92, 1.09] after 100 s) and is not flagged
    res = _step_run([0.3, 0.3])
    R = res.extra["drift_ratio"][:, 1]
    assert R[-1] == pytest.approx(1.0, rel=0.2)
    assert np.all(np.abs(R[res.t >= 100.0] - 1.0) < 0.2)
    assert res.metrics()["drift_monitor"]["flagged"] == [False, False]


def test_monitor_in_results_metrics_and_plot():
    s = copy.deepcopy(BASE)
    s["simulation"].update(duration=2.0, output_dt=0.04)
    s["drift_monitor"] = {
        "tolerance": 0.1,
        "nominal_parameters": list(TwoLinkPlanar.paper().parameters),
    }
    res = adaptarm.simulate(s)
    assert res.extra["drift_ratio"].shape == (res.t.size, 2)
    assert res.extra["drift_input_scaling"].shape == (res.t.size, 2)
    # the ratio uses a pair of copies only once both rows have been excited (analysis.excitation)
    excited = res.extra["drift_excited"] > 0.5
    np.testing.assert_array_equal(
        res.extra["drift_ratio"], ratio_estimate(res.P_hat, TwoLinkPlanar.paper(), 1.0, excited)
    )
    summary = res.metrics()["drift_monitor"]
    assert set(summary) >= {"ratio_estimate", "flagged", "input_scaling_estimate", "tolerance"}
    assert summary["tolerance"] == 0.1
    fig = plot_drift(res)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    # disabled, or a law that does not adapt: no monitor
    s["drift_monitor"] = {"enabled": False}
    assert "drift_monitor" not in adaptarm.simulate(s).metrics()
    assert (
        drift_summary(attach_drift_monitor(res, TwoLinkPlanar.paper(), {"enabled": False}))
        is not None
    )


def test_unexcited_ratio_series_is_frozen_in_a_result_and_writable_from_the_function():
    # the paper's cubic never excites row 1: no pair counts, a_2 / a_1 is NaN throughout. The
    # Result keeps one frozen row repeated; the public function returns an array of its own
    s = copy.deepcopy(BASE)
    s["trajectory"] = {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0}
    s["simulation"].update(duration=1.0, output_dt=0.008)
    res = adaptarm.simulate(s)
    R = res.extra["drift_ratio"]
    assert R.shape == (res.t.size, 2) and not R.flags.writeable
    with pytest.raises(ValueError):
        R.setflags(write=True)
    np.testing.assert_array_equal(R[:, 0], 1.0)
    assert np.isnan(R[:, 1]).all()
    excited = res.extra["drift_excited"] > 0.5
    assert not excited[:, 0].any()
    direct = ratio_estimate(res.P_hat, TwoLinkPlanar.paper(), 1.0, excited)
    np.testing.assert_array_equal(direct, R)
    assert direct.flags.writeable and direct.flags.c_contiguous
    direct[0, 0] = 2.0  # its own memory
    assert R[0, 0] == 1.0


@pytest.mark.slow
def test_step_of_a1_on_two_sines_per_joint_is_reported_within_10_percent():
    # two sines per joint (0.3 + 0.7 Hz, 0.5 + 1.1 Hz): a gravity column of order 10 beside
    # acceleration columns of order 1 left W_1 with lambda_min / lambda_max about 3e-4, and the
    # monitor said "not excited"; the measure normalised by the diagonal is >= 0.03 on every
    # window (analysis/excitation.py), so a_2 / a_1 (1 -> 2 at 50 s) is reported (measured 2.07)
    s = copy.deepcopy(BASE)
    s["trajectory"]["frequency"] = [[0.3, 0.7], [0.5, 1.1]]
    s["plant"]["input_scaling_change"] = {"kind": "step", "at": 50.0, "to": [0.3, 0.6]}
    s["drift_monitor"] = {}
    res = adaptarm.simulate(s)
    m = res.metrics()["drift_monitor"]
    assert m["excited"] == [True, True]
    assert m["true_ratio"] == [1.0, 2.0]
    assert m["ratio_estimate"][1] == pytest.approx(2.0, rel=0.1)
    # the paper's cubic, on the same monitor: row 1 is still not excited
    s["trajectory"] = {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0}
    s["simulation"].update(duration=5.0)
    s["plant"].pop("input_scaling_change")
    cubic = adaptarm.simulate(s).metrics()["drift_monitor"]
    assert cubic["excited"] == [False, True] and cubic["ratio_estimate"][1] == "not excited"
