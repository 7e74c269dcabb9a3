"""Honest estimates: the per-row excitation measure (analysis/excitation.py) and the drift
monitor's gate on it.

Findings of issue 11 held here: on the paper's single cubic (q_2 = 2 q_1 throughout) row 1 of
Psi is never excited (lambda_min ~1e-14 of lambda_max 183 over the move) and the drift monitor
says "not excited" where it used to report a_2 / a_1 = 1.46 (truth 1.0); three moves through
[1, 2], [-0.5, 1], [0.5, -1] excite both rows (condition numbers 428 and 195) and the ratio is
reported; gradient adaptation on that finite motion does not reach M(A_hat A^-1) P.
"""

import copy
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
    lmin, lmax = windowed_measure(t, rows, 1.0)
    for k in (0, 10, 100, 199):
        for i, F in enumerate(rows):
            sel = np.flatnonzero((t >= t[k] - 1.0) & (t <= t[k]))
            W = np.zeros((F.shape[1],) * 2)
            for a, b in zip(sel[:-1], sel[1:]):
                W += 0.5 * (np.outer(F[a], F[a]) + np.outer(F[b], F[b])) * (t[b] - t[a])
            ev = np.linalg.eigvalsh(W) if sel.size > 1 else np.zeros(1)
            assert lmax[k, i] == pytest.approx(max(ev[-1], 0.0), rel=1e-9, abs=1e-12)
            assert lmin[k, i] == pytest.approx(max(ev[0], 0.0), rel=1e-6, abs=1e-9)
    # past the memory budget (large blocks, long runs): the same W on a coarser grid, held
    monkeypatch.setattr(ex, "MEMORY_BUDGET", 200 * 25 * 8.0)
    cmin, cmax = windowed_measure(t, rows, 1.0)
    changed = np.flatnonzero(np.diff(cmax[:, 0]) != 0) + 1
    assert 0 < changed.size < 150                           # evaluated every few samples only
    for k in changed:
        assert cmax[k, 0] == pytest.approx(lmax[k, 0], rel=1e-9)
        assert cmin[k, 0] == pytest.approx(lmin[k, 0], rel=1e-6, abs=1e-9)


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
    F = regressor_history(ARM, cubic.q_d[move], cubic.qd_d[move], cubic.qd_d[move],
                          cubic.qdd_d[move])[0]
    W = F.T @ F * 1e-3
    ev = np.linalg.eigvalsh(W)
    assert ev[-1] == pytest.approx(183.0, rel=0.01)       # measured 182.8
    assert abs(ev[0]) < 1e-12                              # measured ~1e-15 (rounding)
    exc = excitation(cubic, ARM)
    assert exc.excited_so_far[-1].tolist() == [False, True]
    assert exc.measure[:, 0].max() < 1e-12                 # measured 1.3e-16
    assert exc.measure[:, 1].max() > 10 * DEFAULT_THRESHOLD  # row 2 is excited: 3.6e-2
    assert exc.spans[0] == []
    # the law's own closed-loop Psi (tracking errors add a little): row 1 still not excited
    ctrl = build(adaptarm.load_scenario(_sampled("paper.toml"))).controller
    closed = excitation(cubic, ARM, signals="closed-loop", controller=ctrl)
    assert closed.excited_so_far[-1].tolist() == [False, True]
    assert closed.measure[:, 0].max() < DEFAULT_THRESHOLD / 3   # measured 1.5e-4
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
    shaded = {ax.get_ylabel(): len(ax.patches) for ax in fig.axes if ax.get_visible()}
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
    cond = 1.0 / exc.measure[-1]
    assert cond[0] == pytest.approx(428.0, rel=0.01)      # measured 427.6
    assert cond[1] == pytest.approx(195.0, rel=0.01)      # measured 194.5
    one_move = trajectory_excitation(Cubic([0.0, 0.0], [1.0, 2.0], 1.0), ARM, 1.0, window=1.0, dt=1e-3)
    assert one_move.measure[-1, 0] < 1e-12             # one move: row 1 singular


def test_drift_ratio_is_reported_on_the_waypoints(waypoints):
    exc = excitation(waypoints, ARM)
    assert exc.excited_so_far[-1].all() and exc.excited_at_end.all()
    # row 2 is excited once the first move is mostly done, row 1 only with the second move
    first = [spans[0][0] for spans in exc.spans]
    assert 1.0 < first[0] < 2.0 and 0.5 < first[1] < first[0]
    drift = waypoints.metrics()["drift_monitor"]
    assert drift["excited"] == [True, True]
    assert isinstance(drift["ratio_estimate"][1], float)
    R = waypoints.extra["drift_ratio"][:, 1]
    assert np.isnan(R[waypoints.t < first[0]]).all() and np.isfinite(R[waypoints.t >= first[0]]).all()


def test_gradient_adaptation_does_not_reach_the_eq24_limit_on_the_waypoints(waypoints):
    """The baseline later laws must beat: excited rows, a finite motion, Gamma = 0.5 I.

    Measured: |P_hat - M(A_hat A^-1) P| = 3.52 at t = 0 and 3.30 at 6 s (sampled, 1 kHz);
    a_2 / a_1 is then reported as 1.31 (truth 1.0)."""
    target = waypoints.target_parameters
    d0 = np.linalg.norm(waypoints.P_hat[0] - target)
    dT = np.linalg.norm(waypoints.P_hat[-1] - target)
    assert d0 == pytest.approx(3.52, abs=0.01)
    assert dT == pytest.approx(3.30, abs=0.02)
    assert dT > 0.9 * d0                                   # not reached, barely closer
    assert waypoints.metrics()["drift_monitor"]["ratio_estimate"][1] == pytest.approx(1.31, abs=0.02)


def test_batch_rows_gate_like_single_runs():
    scns = [_sampled("paper.toml"), _sampled("waypoints.toml")]
    for s in scns:
        s["simulation"]["duration"] = 3.0
    rows = run_batch(scns, parallel=False)
    for s, row in zip(scns, rows):
        assert row == dict(flatten_metrics(adaptarm.simulate(s).metrics()), status="ok",
                           engine="compiled")
    assert [r["drift_monitor_excited_1"] for r in rows] == [0.0, 1.0]


# ----------------------------------------------------------------------------- real time
@pytest.mark.parametrize("name, excited", [("paper.toml", [False, True]),
                                           ("waypoints.toml", [True, True])])
def test_realtime_ratio_only_for_excited_rows(name, excited):
    s = _sampled(name)
    res = adaptarm.simulate(s)
    ctrl = Controller.from_scenario(s, max_dt=0.02)   # the replay below steps at 100 Hz
    assert ctrl.excited().tolist() == [False, False]
    for k in range(0, res.t.size, 10):          # replay the run's measurements at 100 Hz
        ctrl.step(res.t[k], res.q[k], res.qd[k])
    assert ctrl.excited().tolist() == excited
    ratio = ctrl.ratio_estimate()
    assert np.isfinite(ratio[1]) == all(excited)
    assert ctrl.drifted(1e-6)[1] == all(excited)   # an unexcited joint is never flagged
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
