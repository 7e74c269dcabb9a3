"""Honest estimates: the per-row excitation measure (analysis/excitation.py) and the drift
monitor's gate on it.

Findings of issue 11 held here: on the paper's single cubic (q_2 = 2 q_1 throughout) row 1 of
Psi is never excited (lambda_min ~1e-14 of lambda_max 183 over the move) and the drift monitor
says "not excited" where it used to report a_2 / a_1 = 1.46 (truth 1.0); three moves through
[1, 2], [-0.5, 1], [0.5, -1] excite both rows (condition numbers 428 and 195, 11 and 5.8 once
normalised by the diagonal) and the ratio is reported; gradient adaptation on that finite motion
does not reach M(A_hat A^-1) P.
"""

from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.analysis.drift import ratio_estimate
from adaptarm.analysis.excitation import (
    DEFAULT_THRESHOLD,
    ExcitationTracker,
    excitation,
    regressor_history,
    spans_of,
    trajectory_excitation,
    windowed_measure,
)
from adaptarm.batch import flatten_metrics, run_batch
from adaptarm.errors import AdaptarmError
from adaptarm.models import TwoLinkPlanar
from adaptarm.realtime import Controller
from adaptarm.scenario import build, read_toml
from adaptarm.trajectories import Cubic, Waypoints

ROOT = Path(__file__).resolve().parents[1]
ARM = TwoLinkPlanar.paper()
POINTS = [[1.0, 2.0], [-0.5, 1.0], [0.5, -1.0]]


def _sampled(name):
    """An example scenario run in sampled mode at 1 kHz (the compiled loop: quick)."""
    s = read_toml(ROOT / "examples" / name)
    s["simulation"].update(mode="sampled", rate_hz=1000.0)
    for key in ("method", "rtol", "atol", "max_evaluations"):  # continuous-only keys
        s["simulation"].pop(key, None)
    return s


@pytest.fixture(scope="module")
def cubic():
    return adaptarm.simulate(_sampled("paper.toml"))


@pytest.fixture(scope="module")
def waypoints():
    return adaptarm.simulate(_sampled("waypoints.toml"))


# --------------------------------------------------------------------------- the measure itself
def test_windowed_measure_is_the_eigenvalues_of_the_trapezoidal_information_matrix(monkeypatch):
    import adaptarm.analysis.excitation as ex

    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 3.0, 200))
    rows = [rng.normal(size=(200, 5)), rng.normal(size=(200, 3))]
    mu, lmin, lmax = windowed_measure(t, rows, 1.0)
    for k in (0, 10, 100, 199):
        for i, F in enumerate(rows):
            sel = np.flatnonzero((t >= t[k] - 1.0) & (t <= t[k]))
            W = np.zeros((F.shape[1],) * 2)
            for a, b in zip(sel[:-1], sel[1:], strict=True):
                W += 0.5 * (np.outer(F[a], F[a]) + np.outer(F[b], F[b])) * (t[b] - t[a])
            ev = np.linalg.eigvalsh(W) if sel.size > 1 else np.zeros(1)
            assert lmax[k, i] == pytest.approx(max(ev[-1], 0.0), rel=1e-9, abs=1e-12)
            assert lmin[k, i] == pytest.approx(max(ev[0], 0.0), rel=1e-6, abs=1e-9)
            if sel.size > F.shape[1]:  # the measure: W normalised by its diagonal
                d = np.sqrt(np.diag(W))
                c = np.linalg.eigvalsh(W / np.outer(d, d))
                assert mu[k, i] == pytest.approx(c[0] / c[-1], rel=1e-6)
            else:  # fewer samples than columns: W is singular
                assert mu[k, i] == 0.0
    # past the memory budget (large blocks, long runs): the same W on a coarser grid, held
    monkeypatch.setattr(ex, "MEMORY_BUDGET", 200 * 25 * 8.0)
    cmu, cmin, cmax = windowed_measure(t, rows, 1.0)
    changed = np.flatnonzero(np.diff(cmax[:, 0]) != 0) + 1
    assert 0 < changed.size < 150  # evaluated every few samples only
    for k in changed:
        assert cmax[k, 0] == pytest.approx(lmax[k, 0], rel=1e-9)
        assert cmin[k, 0] == pytest.approx(lmin[k, 0], rel=1e-6, abs=1e-9)
        assert cmu[k, 0] == pytest.approx(mu[k, 0], rel=1e-6, abs=1e-12)


def test_measure_is_scale_free_and_spans_are_the_true_runs():
    w = Waypoints([0.0, 0.0], POINTS, [1.0, 1.0, 1.0], dwell=0.5)
    a = trajectory_excitation(w, ARM, 8.0, window=2.0)

    class Scaled(TwoLinkPlanar):  # the same regressor times 10: the same excitation
        def regressor_into(self, q, qd, qr_d, qr_dd, out):
            super().regressor_into(q, qd, qr_d, qr_dd, out)
            out *= 10.0
            return out

    b = trajectory_excitation(w, Scaled(ARM.parameters), 8.0, window=2.0)
    np.testing.assert_allclose(a.measure, b.measure, rtol=1e-9, atol=1e-13)  # cumsum rounding
    assert spans_of(np.arange(6.0), [0, 1, 1, 0, 1, 1]) == [(1.0, 2.0), (4.0, 5.0)]
    assert spans_of(np.arange(3.0), [0, 0, 0]) == []
    # excited spans: the window must hold two moves; held at the end, the window empties
    for i, spans in enumerate(a.spans):
        assert spans and all(a.excited[(a.t >= s) & (a.t <= e), i].all() for s, e in spans)
    assert not a.excited_at_end.any() and a.excited_so_far[-1].all()
    for bad in ({"window": 0.0}, {"threshold": 0.0}, {"threshold": 2.0}):
        with pytest.raises(AdaptarmError):
            trajectory_excitation(w, ARM, 1.0, **bad)


# -------------------------------------------------------------------------- the paper's cubic
def test_paper_cubic_never_excites_row_1(cubic):
    # along the move q_d2 = 2 q_d1, so q_r1'' and q_r2'' of row 1 are proportional
    move = cubic.t <= 1.0
    F = regressor_history(
        ARM, cubic.q_d[move], cubic.qd_d[move], cubic.qd_d[move], cubic.qdd_d[move]
    )[0]
    W = F.T @ F * 1e-3
    ev = np.linalg.eigvalsh(W)
    assert ev[-1] == pytest.approx(183.0, rel=0.01)  # measured 182.8
    assert abs(ev[0]) < 1e-12  # measured ~1e-15 (rounding)
    exc = excitation(cubic, ARM)
    assert exc.excited_so_far[-1].tolist() == [False, True]
    assert exc.measure[:, 0].max() < 1e-12  # measured 1.3e-16
    assert exc.measure[:, 1].max() > 10 * DEFAULT_THRESHOLD  # row 2 is excited: 3.6e-2
    assert exc.spans[0] == []
    # the law's own closed-loop Psi (tracking errors add a little): row 1 still not excited
    ctrl = build(adaptarm.load_scenario(_sampled("paper.toml"))).controller
    closed = excitation(cubic, ARM, signals="closed-loop", controller=ctrl)
    assert closed.excited_so_far[-1].tolist() == [False, True]
    assert closed.measure[:, 0].max() < DEFAULT_THRESHOLD  # measured 5.9e-4
    with pytest.raises(AdaptarmError, match="needs the run's controller"):
        excitation(cubic, ARM, signals="closed-loop")


def test_drift_monitor_says_not_excited_on_the_paper_cubic(cubic):
    drift = cubic.metrics()["drift_monitor"]
    # what the monitor used to report: a_2 / a_1 = 1.46 (truth 1.0), meaningless
    assert ratio_estimate(cubic.P_hat[-1], ARM, 1.0)[1] == pytest.approx(1.46, abs=0.01)
    assert drift["ratio_estimate"] == [1.0, "not excited"]
    assert drift["excited"] == [False, True]
    assert drift["true_ratio"] == [1.0, 1.0]
    assert np.isnan(cubic.extra["drift_ratio"][:, 1]).all()
    # with a tolerance the unexcited joint is not flagged (it was: 46 % off)
    s = _sampled("paper.toml")
    s["drift_monitor"] = {"tolerance": 0.2}
    assert adaptarm.simulate(s).metrics()["drift_monitor"]["flagged"] == [False, False]
    # batch rows carry the same gate (the kernel keeps no history: the gate reads the reference)
    row = flatten_metrics(cubic.metrics())
    assert np.isnan(row["drift_monitor_ratio_estimate_2"]) and row["drift_monitor_excited_1"] == 0.0


def test_parameter_figure_shades_only_the_excited_row(cubic):
    from adaptarm.plots import parameter_figure

    fig = parameter_figure(cubic)
    # each axis says its parameter and its unit ("P1 [kg m²]", "P4 [N m]")
    shaded = {
        ax.get_ylabel().split(" [")[0]: len(ax.patches) for ax in fig.axes if ax.get_visible()
    }
    names = ARM.parameter_names
    # P1..P5 are row 1 (never excited), P6..P8 row 2 (excited from the move on)
    assert [shaded[k] for k in names[:5]] == [0] * 5
    assert all(shaded[k] >= 1 for k in names[5:])
    from adaptarm.analysis.drift import plot_drift

    texts = [t.get_text() for t in plot_drift(cubic).axes[0].texts]
    assert texts == ["a2/a1: not excited"]


# ---------------------------------------------------------------------------- the waypoints
def test_waypoint_moves_excite_both_rows_with_the_issues_condition_numbers():
    w = Waypoints([0.0, 0.0], POINTS, [1.0, 1.0, 1.0])
    exc = trajectory_excitation(w, ARM, 3.0, window=3.0, dt=1e-3)
    raw = exc.lambda_max[-1] / exc.lambda_min[-1]  # W_i's own condition numbers
    assert raw[0] == pytest.approx(428.0, rel=0.01)  # measured 427.2
    assert raw[1] == pytest.approx(195.0, rel=0.01)  # measured 194.4
    # normalised by the diagonal (the measure), the units of the columns drop out
    cond = 1.0 / exc.measure[-1]
    assert cond[0] == pytest.approx(11.3, rel=0.01)  # measured 11.32
    assert cond[1] == pytest.approx(5.8, rel=0.01)  # measured 5.79
    one_move = trajectory_excitation(
        Cubic([0.0, 0.0], [1.0, 2.0], 1.0), ARM, 1.0, window=1.0, dt=1e-3
    )
    assert one_move.measure[-1, 0] < 1e-12  # one move: row 1 singular


def test_drift_ratio_is_reported_on_the_waypoints(waypoints):
    exc = excitation(waypoints, ARM)
    assert exc.excited_so_far[-1].all() and exc.excited_at_end.all()
    # row 2 is excited within the first move, row 1 only with the second move
    first = [spans[0][0] for spans in exc.spans]
    assert 1.0 < first[0] < 2.0 and 0.0 < first[1] < 1.0
    drift = waypoints.metrics()["drift_monitor"]
    assert drift["excited"] == [True, True]
    assert isinstance(drift["ratio_estimate"][1], float)
    R = waypoints.extra["drift_ratio"][:, 1]
    assert np.isnan(R[waypoints.t < first[0]]).all()
    assert np.isfinite(R[waypoints.t >= first[0]]).all()


def test_gradient_adaptation_does_not_reach_the_eq24_limit_on_the_waypoints(waypoints):
    """The baseline later laws must beat: excited rows, a finite motion, Gamma = 0.5 I.

    Measured: |P_hat - M(A_hat A^-1) P| = 3.52 at t = 0 and 3.30 at 6 s (sampled, 1 kHz);
    a_2 / a_1 is then reported as 1.31 (truth 1.0)."""
    target = waypoints.target_parameters
    d0 = np.linalg.norm(waypoints.P_hat[0] - target)
    dT = np.linalg.norm(waypoints.P_hat[-1] - target)
    assert d0 == pytest.approx(3.52, abs=0.01)
    assert dT == pytest.approx(3.30, abs=0.02)
    assert dT > 0.9 * d0  # not reached, barely closer
    ratio = waypoints.metrics()["drift_monitor"]["ratio_estimate"][1]
    assert ratio == pytest.approx(1.31, abs=0.02)


def test_batch_rows_gate_like_single_runs():
    scns = [_sampled("paper.toml"), _sampled("waypoints.toml")]
    for s in scns:
        s["simulation"]["duration"] = 3.0
    rows = run_batch(scns, parallel=False)
    for s, row in zip(scns, rows, strict=True):
        assert row == dict(
            flatten_metrics(adaptarm.simulate(s).metrics()), status="ok", engine="compiled"
        )
    assert [r["drift_monitor_excited_1"] for r in rows] == [0.0, 1.0]


# ----------------------------------------------------------------------------- real time
@pytest.mark.parametrize(
    "name, excited", [("paper.toml", [False, True]), ("waypoints.toml", [True, True])]
)
def test_realtime_ratio_only_for_excited_rows(name, excited):
    s = _sampled(name)
    res = adaptarm.simulate(s)
    ctrl = Controller.from_scenario(s, max_dt=0.02)  # the replay below steps at 100 Hz
    assert ctrl.excited().tolist() == [False, False]
    for k in range(0, res.t.size, 10):  # replay the run's measurements at 100 Hz
        ctrl.step(res.t[k], res.q[k], res.qd[k])
    assert ctrl.excited().tolist() == excited
    ratio = ctrl.ratio_estimate()
    assert np.isfinite(ratio[1]) == all(excited)
    assert ctrl.drifted(1e-6)[1] == all(excited)  # an unexcited joint is never flagged
    ctrl.reset()
    ctrl.step(0.0, res.q[0], res.qd[0])
    assert ctrl.excited().tolist() == [False, False]


def test_tracker_matches_the_whole_history():
    w = Waypoints([0.0, 0.0], POINTS, [1.0, 1.0, 1.0], dwell=0.5)
    tr = ExcitationTracker(w, ARM)
    whole = trajectory_excitation(w, ARM, 6.0, dt=tr.dt)
    for t in np.arange(0.0, 6.0, 0.05):
        got = tr.update(t)
        k = np.searchsorted(whole.t, t + 1e-12) - 1
        # lazily updated: never ahead of the history, at most window / 10 behind
        assert np.all(got <= whole.excited_so_far[k])
        k_lag = np.searchsorted(whole.t, t - tr.window / 10 - 1e-9) - 1
        assert k_lag < 0 or np.all(got >= whole.excited_so_far[k_lag])


def test_a_motion_key_reuses_an_answer_only_on_the_same_grid():
    """With ``motion_key`` the cache names the motion, not its samples' bytes; an answer is
    reused only where its grid t is the same, so a run on another grid of the same length
    gets its own measure."""
    from adaptarm.analysis.excitation import excitation_of
    from adaptarm.trajectories import Sines

    model = TwoLinkPlanar()
    traj = Sines([0.0, 0.0], [[0.5, 0.2], [0.3, 0.4]], [[0.5, 1.3], [0.7, 1.1]])
    t1 = np.arange(2001) * 1e-3
    t2 = t1 + 0.37  # same length, another stretch of the motion
    r1, r2 = traj.sample(t1), traj.sample(t2)
    a = excitation_of(t1, model, r1[0], r1[1], r1[1], r1[2], motion_key="m")
    again = excitation_of(t1, model, r1[0], r1[1], r1[1], r1[2], motion_key="m")
    b = excitation_of(t2, model, r2[0], r2[1], r2[1], r2[2], motion_key="m")
    fresh = excitation_of(t2, model, r2[0], r2[1], r2[1], r2[2])  # no key: from the bytes
    assert again is a
    np.testing.assert_array_equal(b.t, t2)
    np.testing.assert_array_equal(b.measure, fresh.measure)
    assert not np.array_equal(b.measure, a.measure)


# ------------------------------------------------------- scale-free, structural, calibrated
OFFSET = [0.3, 0.8]
#: sines of 1 to 4 frequencies per joint (Hz), amplitudes 0.25 / f rad (alike velocities)
FREQUENCIES = {
    1: [[0.3], [0.5]],
    2: [[0.3, 0.7], [0.5, 1.1]],
    3: [[0.3, 0.7, 1.3], [0.5, 1.1, 1.7]],
    4: [[0.3, 0.7, 1.3, 1.9], [0.5, 1.1, 1.7, 2.3]],
}


def _sines(k):
    from adaptarm.trajectories import Sines

    fr = FREQUENCIES[k]
    return Sines(OFFSET, [[0.25 / f for f in row] for row in fr], fr)


def test_measure_does_not_change_when_a_column_is_rescaled():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 4.0, 400)
    F = rng.normal(size=(400, 4)) + np.sin(t)[:, None] * [1.0, 2.0, 0.0, -1.0]
    for j in range(4):
        for c in (1e3, 1e-3):
            G = F.copy()
            G[:, j] *= c
            (a, la, ha), (b, lb, hb) = windowed_measure(t, [F], 1.0), windowed_measure(t, [G], 1.0)
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)
            full = t >= 1.0
            assert not np.allclose(lb[full] / hb[full], la[full] / ha[full])  # W's own moves

    # a unit of the regressor's gravity column (P5, P8: g times masses and lengths) in mm
    class Milli(TwoLinkPlanar):
        def regressor_into(self, q, qd, qr_d, qr_dd, out):
            super().regressor_into(q, qd, qr_d, qr_dd, out)
            out[:, [4, 7]] *= 1e3
            return out

    a = trajectory_excitation(_sines(2), ARM, 30.0, dt=1e-2)
    b = trajectory_excitation(_sines(2), Milli(ARM.parameters), 30.0, dt=1e-2)
    np.testing.assert_allclose(b.measure, a.measure, rtol=1e-8, atol=1e-12)
    np.testing.assert_array_equal(b.excited, a.excited)
    assert a.excited[a.t >= 5.0].all()


def test_dependent_or_zero_columns_are_never_excited_at_any_threshold():
    import warnings

    from adaptarm.analysis.excitation import excitation_of, information_measure

    t = np.linspace(0.0, 6.0, 601)
    rng = np.random.default_rng(2)
    live = rng.normal(size=(601, 3))
    zero_later = live.copy()
    zero_later[t > 2.0, 1] = 0.0  # a column that stops (a move ends)
    collinear = live.copy()
    collinear[:, 2] = 2.0 * collinear[:, 0]  # exactly collinear all along
    zero = live.copy()
    zero[:, 0] = 0.0  # identically zero
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division by zero, no warning
        with np.errstate(all="raise"):
            mu, _, _ = windowed_measure(t, [live, zero_later, collinear, zero], 1.0)
            assert information_measure(np.zeros((2, 3, 3))).tolist() == [0.0, 0.0]
    assert (mu[t >= 1.0, 0] > 0.1).all()  # independent noise: well excited
    assert (mu[t > 3.01, 1] == 0.0).all() and (mu[(t >= 1.0) & (t <= 2.0), 1] > 0.1).all()
    assert (mu[:, 2] == 0.0).all() and (mu[:, 3] == 0.0).all()
    # the paper's cubic: row 1 exactly 0, so not excited even at a threshold of 1e-300
    w = Cubic([0.0, 0.0], [1.0, 2.0], 1.0)
    t = np.arange(5001) * 1e-3
    r = w.sample(t)
    exc = excitation_of(t, ARM, r[0], r[1], r[1], r[2], threshold=1e-300)
    assert (exc.measure[:, 0] == 0.0).all() and not exc.excited_so_far[-1, 0]


def test_threshold_separates_motions_that_converge_from_those_that_cannot():
    """The calibration of DEFAULT_THRESHOLD (analysis/excitation.py's table): structurally
    singular rows give 0, the cubic's closed-loop Psi stays below it, and every window of
    sines of 2-4 frequencies per joint lies well above it."""
    cubic = trajectory_excitation(Cubic([0.0, 0.0], [1.0, 2.0], 1.0), ARM, 5.0, dt=1e-3)
    assert (cubic.measure[:, 0] == 0.0).all()
    for k in (2, 3, 4):
        exc = trajectory_excitation(_sines(k), ARM, 150.0, dt=1e-2)
        full = exc.t >= exc.window
        assert (exc.measure[full] > 10 * DEFAULT_THRESHOLD).all()  # measured >= 0.017
    one = trajectory_excitation(_sines(1), ARM, 150.0, dt=1e-2)
    assert np.median(one.measure[one.t >= 5.0, 0]) > DEFAULT_THRESHOLD  # weak: 3e-3
    w = Waypoints([0.0, 0.0], POINTS, [1.0, 1.0, 1.0], dwell=0.5)
    assert trajectory_excitation(w, ARM, 6.0, dt=1e-3).excited_so_far[-1].all()


@pytest.mark.slow
def test_panda_waypoints_excite_only_the_rows_its_motion_can_identify():
    """Rows 1-4 of the Panda's row-decoupled regressor (the inertial parameters of every body
    beyond the joint) are dependent along four waypoint moves: 0, never excited."""
    from adaptarm.trajectories import Waypoints as W

    scn = adaptarm.load_scenario(read_toml(ROOT / "examples" / "panda.toml"))
    model = build(scn).controller.model
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    points = [
        q0 + d
        for d in (
            [0.5, 0.385, -0.4, 0.456, 0.5, -0.371, 0.615],
            [-0.4, 0.3, 0.4, 0.3, -0.5, 0.3, -0.6],
            [0.3, -0.2, -0.3, -0.4, 0.6, -0.4, 0.5],
            np.zeros(7),
        )
    ]
    exc = trajectory_excitation(W(q0, points, [2.0] * 4, dwell=0.5), model, 10.0, dt=1e-2)
    peak = exc.measure.max(axis=0)
    assert (peak[:4] == 0.0).all()
    assert exc.excited_so_far[-1].tolist() == [False] * 6 + [True]  # row 7: 9e-3


@pytest.mark.slow
def test_excited_rows_approach_the_eq24_limit_and_an_unexcited_row_does_not():
    def run(trajectory, duration):
        return adaptarm.simulate(
            {
                "plant": {"input_scaling": [0.6, 0.6]},
                "controller": {
                    "K": [20.0, 20.0],
                    "Ki": [0.0, 0.0],
                    "gamma": 5.0,
                    "initial_parameters": [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6],
                },
                "trajectory": trajectory,
                "simulation": {
                    "duration": duration,
                    "mode": "sampled",
                    "rate_hz": 1000.0,
                    "substeps": 1,
                    "output_dt": 0.02,
                },
            }
        )

    def distance(res, t):
        k = min(np.searchsorted(res.t, t), res.t.size - 1)
        return np.array(
            [np.linalg.norm(res.P_hat[k, b] - res.target_parameters[b]) for b in ARM.blocks]
        )

    fr = FREQUENCIES[2]
    sines = run(
        {
            "kind": "sines",
            "offset": OFFSET,
            "frequency": fr,
            "amplitude": [[0.25 / f for f in row] for row in fr],
        },
        150.0,
    )
    assert sines.metrics()["drift_monitor"]["excited"] == [True, True]
    d0, d1, d2 = distance(sines, 0.0), distance(sines, 75.0), distance(sines, 150.0)
    assert (d2 < 0.25 * d0).all() and (d2 < d1).all()  # measured 3.43 -> 0.64, 0.79 -> 0.04
    cubic = run({"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0}, 20.0)
    assert cubic.metrics()["drift_monitor"]["excited"] == [False, True]
    c0, c1, c2 = distance(cubic, 0.0), distance(cubic, 5.0), distance(cubic, 20.0)
    assert c2[0] > 0.9 * c0[0] and c2[0] == pytest.approx(c1[0], rel=0.01)  # 3.43 -> 3.17, stays


def test_tracker_and_batch_rows_use_the_scale_free_measure():
    # two sines per joint: W_1's own lambda_min / lambda_max stays near 3e-4 (under the
    # threshold), the measure normalised by its diagonal above 0.03; the real-time tracker and
    # the batch runner's gate say what the single run says
    from adaptarm.trajectories import Sines

    sines = Sines(OFFSET, [[0.8, 0.4], [0.7, 0.4]], FREQUENCIES[2])
    assert ExcitationTracker(sines, ARM).update(30.0).tolist() == [True, True]
    s = _sampled("paper.toml")
    s["trajectory"] = {
        "kind": "sines",
        "offset": OFFSET,
        "amplitude": [[0.8, 0.4], [0.7, 0.4]],
        "frequency": FREQUENCIES[2],
    }
    s["simulation"]["duration"] = 12.0
    res = adaptarm.simulate(s)
    late = res.t >= 5.0
    raw = excitation(res, ARM)
    assert (raw.lambda_min[late, 0] / raw.lambda_max[late, 0] < DEFAULT_THRESHOLD).all()
    assert (res.extra["excitation"][late] > 0.03).all()
    row = run_batch([s], parallel=False)[0]
    assert row["drift_monitor_excited_1"] == 1.0 and row["drift_monitor_excited_2"] == 1.0
    assert res.metrics()["drift_monitor"]["excited"] == [True, True]


def test_read_only_histories_call_the_compiled_regressor_with_the_closed_loops_types():
    # a Result's arrays are read-only; the regressor over them is called on writable copies,
    # so the compiled regressor of a URDF robot (a function of its own, not inlined) is not
    # compiled a second time for read-only arguments
    from adaptarm.control.compiled import step_module
    from adaptarm.models.kernels import kernels_for

    model = TwoLinkPlanar.paper()
    t = np.linspace(0.0, 2.0, 301)
    q = np.column_stack([np.sin(t), np.cos(2 * t)])
    series = [q, np.gradient(q, axis=0), np.cos(q), np.sin(3 * q)]
    for x in series:
        x.flags.writeable = False
    rows = regressor_history(model, *series)
    grid = step_module(kernels_for(model)).regressor_grid
    assert grid.signatures and all(a.mutable for sig in grid.signatures for a in sig[:4])
    # the same rows as the model's own regressor, sample by sample
    out = np.empty((model.dof, model.n_parameters))
    for k in (0, 150, 300):
        model.regressor_into(*(x[k] for x in series), out)
        for i, blk in enumerate(model.blocks):
            np.testing.assert_allclose(rows[i][k], out[i, blk], rtol=1e-13, atol=1e-13)
