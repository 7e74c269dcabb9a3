"""Trajectories: derivatives consistent with the positions, Eq. (27) end conditions, and the
waypoint sequence of cubic moves (C1, rests, held, scalar = sampled, validated keys)."""

import copy

import numpy as np
import pytest

from adaptarm import cli
from adaptarm.errors import ModelError, ScenarioError
from adaptarm.scenario import build_trajectory, load_scenario
from adaptarm.simulation.continuous import segments
from adaptarm.trajectories import Cubic, Sines, Waypoints

#: the sequence of issue 11: three moves in different directions (both rows of Psi excited)
POINTS = [[1.0, 2.0], [-0.5, 1.0], [0.5, -1.0]]


@pytest.mark.parametrize(
    "traj",
    [
        Cubic([0.0, -0.5], [1.0, 2.0], 1.3),
        Sines([0.3, 0.8], [[0.8, 0.4], [0.7]], [[0.25, 0.6], [0.35]]),
        Waypoints([0.2, -0.1], POINTS, [0.7, 1.1, 0.5], dwell=0.3),
        Waypoints([0.0, 0.0], POINTS, [0.9, 0.6, 0.8]),
    ],
)
def test_derivatives_match_finite_differences(traj):
    h = 1e-6
    for t in np.linspace(0.05, 3.0, 17):
        if any(abs(t - b) < 1e-3 for b in traj.breakpoints):
            continue
        r, rp, rm = traj(t), traj(t + h), traj(t - h)
        np.testing.assert_allclose((rp.q_d - rm.q_d) / (2 * h), r.qd_d, atol=1e-7)
        np.testing.assert_allclose((rp.qd_d - rm.qd_d) / (2 * h), r.qdd_d, atol=1e-6)
    grid = np.linspace(0.0, 3.0, 31)
    S = traj.sample(grid)
    for k, t in enumerate(grid):
        np.testing.assert_array_equal(S.q_d[k], traj(t).q_d)


def test_cubic_is_rest_to_rest_and_held():
    c = Cubic([0.0, 0.0], [1.0, 2.0], 1.0)
    np.testing.assert_array_equal(c(0.0).q_d, [0.0, 0.0])
    np.testing.assert_array_equal(c(0.0).qd_d, [0.0, 0.0])
    np.testing.assert_allclose(c(1.0).q_d, [1.0, 2.0])
    for t in (1.0, 2.5):
        np.testing.assert_array_equal(c(t).qd_d, [0.0, 0.0])
        np.testing.assert_array_equal(c(t).qdd_d, [0.0, 0.0])
    np.testing.assert_allclose(c(0.5).q_d, [0.5, 1.0])


def test_waypoints_are_c1_rest_at_each_point_and_hold_at_the_last():
    q0, T, dwell = [0.2, -0.1], [0.7, 1.1, 0.5], 0.3
    w = Waypoints(q0, POINTS, T, dwell=dwell)
    starts = [0.0, 1.0, 2.4]
    ends = [0.7, 2.1, 2.9]
    np.testing.assert_allclose(w.starts, starts, atol=1e-15)
    np.testing.assert_allclose(w.ends, ends, atol=1e-15)
    # the integrators split at every move's start and end (a dwell ends where a move starts)
    assert w.breakpoints == pytest.approx(sorted(set(starts[1:] + ends)), abs=1e-15)
    edges = [a for a, _ in segments(4.0, w.breakpoints)][1:]
    assert edges == list(w.breakpoints)
    # C1: q_d and q_d' continuous across every breakpoint (q_d'' jumps there)
    eps = 1e-9
    for b in w.breakpoints:
        lo, hi = w(b - eps), w(b + eps)
        np.testing.assert_allclose(lo.q_d, hi.q_d, atol=1e-7)
        np.testing.assert_allclose(lo.qd_d, hi.qd_d, atol=1e-6)
    # every move is Eq. (27) from one point to the next: at its middle, half way and at peak speed
    pts = np.vstack([q0, POINTS])
    for k in range(3):
        mid = w(starts[k] + T[k] / 2)
        np.testing.assert_allclose(mid.q_d, (pts[k] + pts[k + 1]) / 2, atol=1e-14)
        np.testing.assert_allclose(mid.qd_d, 1.5 * (pts[k + 1] - pts[k]) / T[k], atol=1e-12)
        np.testing.assert_allclose(w(w.starts[k]).q_d, pts[k], atol=1e-14)
        np.testing.assert_array_equal(w(w.starts[k]).qd_d, [0.0, 0.0])
    # at rest for the dwell (exactly the waypoint, zero velocity and acceleration)
    for k in range(2):
        for t in np.linspace(w.ends[k], w.ends[k] + dwell, 7)[:-1]:
            r = w(t)
            np.testing.assert_allclose(r.q_d, POINTS[k], atol=1e-14)
            np.testing.assert_array_equal(r.qd_d, [0.0, 0.0])
            np.testing.assert_array_equal(r.qdd_d, [0.0, 0.0])
    # held at the last point, and at q0 before the start
    for t in (w.ends[-1], 3.5, 100.0):
        np.testing.assert_array_equal(w(t).q_d, POINTS[-1])
        np.testing.assert_array_equal(w(t).qd_d, [0.0, 0.0])
        np.testing.assert_array_equal(w(t).qdd_d, [0.0, 0.0])
    np.testing.assert_array_equal(w(-1.0).q_d, q0)


@pytest.mark.parametrize("dwell", [0.0, 0.4])
def test_waypoints_scalar_and_sampled_evaluation_agree(dwell):
    w = Waypoints([0.0, 0.0], POINTS, [1.0, 1.0, 1.0], dwell=dwell)
    grid = np.concatenate([np.linspace(-0.5, 5.0, 301), w.breakpoints])
    S = w.sample(grid)
    for k, t in enumerate(grid):
        r = w(t)
        np.testing.assert_array_equal(S.q_d[k], r.q_d)
        np.testing.assert_array_equal(S.qd_d[k], r.qd_d)
        np.testing.assert_array_equal(S.qdd_d[k], r.qdd_d)


@pytest.mark.parametrize(
    "args, match",
    [
        (([0, 0], [[1, 2, 3]], [1.0]), "points must be a list of joint vectors of 2"),
        (([0, 0], POINTS, [1.0, 1.0]), "durations must have one entry per point"),
        (([0, 0], POINTS, [1.0, 0.0, 1.0]), "durations must be finite and positive"),
        (([0, 0], POINTS, [1.0, 1.0, 1.0], -0.1), "dwell must be finite and not negative"),
    ],
)
def test_waypoints_constructor_rejects_bad_arguments(args, match):
    with pytest.raises(ModelError, match=match):
        Waypoints(*args)


@pytest.mark.parametrize("T", [5e-324, 1e-12])
def test_moves_shorter_than_the_shortest_are_refused_saying_the_bound(T):
    from adaptarm.trajectories import MIN_DURATION

    with pytest.raises(ModelError, match=f"durations must be at least {MIN_DURATION:g} s"):
        Waypoints([0, 0], POINTS, [1.0, T, 1.0])
    with pytest.raises(ModelError, match=f"tf must be at least {MIN_DURATION:g} s"):
        Cubic([0, 0], [1, 1], T)
    # the shortest move allowed is a number everywhere, mid-move as at its ends
    w = Waypoints([0, 0], POINTS, [1.0, MIN_DURATION, 1.0])
    t = np.array([0.5, 1.0, 1.0 + MIN_DURATION / 2, 1.0 + MIN_DURATION, 1.5])
    ref = w.sample(t)
    assert all(np.isfinite(x).all() for x in ref)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("durations", [1.0, 5e-324, 1.0], "trajectory.durations[1]: must be at least 1e-06 s"),
        ("tf", 5e-324, "trajectory.tf: must be at least 1e-06 s"),
    ],
)
def test_scenario_moves_shorter_than_the_shortest_name_the_key(key, value, message):
    traj = copy.deepcopy(WAYPOINTS) if key == "durations" else {"qf": [1.0, 1.0], "tf": 1.0}
    traj[key] = value
    with pytest.raises(ScenarioError) as exc:
        load_scenario({"controller": {"K": 20.0}, "trajectory": traj})
    assert str(exc.value).startswith(message)


WAYPOINTS = {
    "kind": "waypoints",
    "q0": [0.0, 0.0],
    "points": POINTS,
    "durations": [1.0, 1.0, 1.0],
    "dwell": 0.5,
}


def test_waypoints_scenario_defaults_and_build():
    traj = dict(WAYPOINTS)
    del traj["q0"], traj["dwell"]
    scn = load_scenario({"controller": {"K": 20.0}, "trajectory": traj})
    assert scn["trajectory"] == {
        "kind": "waypoints",
        "q0": [0.0, 0.0],
        "points": POINTS,
        "durations": [1.0, 1.0, 1.0],
        "dwell": 0.0,
    }
    w = build_trajectory(scn["trajectory"])
    assert isinstance(w, Waypoints) and w.breakpoints == (1.0, 2.0, 3.0)
    assert load_scenario(scn.to_dict())["trajectory"] == scn["trajectory"]  # validates again


def _bad(key, value):
    traj = copy.deepcopy(WAYPOINTS)
    if value is None:
        del traj[key]
    else:
        traj[key] = value
    return {"controller": {"K": 20.0}, "trajectory": traj}


BAD_WAYPOINTS = [
    (_bad("points", None), "trajectory.points: missing required key"),
    (_bad("points", []), "trajectory.points: must be a non-empty list of joint vectors, got []"),
    (_bad("points", [1.0, 2.0]), "trajectory.points[0]: must be a list of numbers, got 1.0"),
    (_bad("points", [[1.0, 2.0], [1.0]]), "trajectory.points[1]: must have 2 entries, got 1"),
    (_bad("points", [[1.0, "a"]]), "trajectory.points[0][1]: must be a number, got 'a'"),
    (
        _bad("durations", [1.0, 1.0]),
        "trajectory.durations: must have one entry per point (3), got 2",
    ),
    (_bad("durations", [1.0, 0.0, 1.0]), "trajectory.durations[1]: must be positive, got 0.0"),
    (_bad("durations", [1.0, -2.0, 1.0]), "trajectory.durations[1]: must be positive, got -2.0"),
    (_bad("durations", 1.0), "trajectory.durations: must be a list of numbers, got 1.0"),
    (_bad("dwell", -0.5), "trajectory.dwell: must not be negative, got -0.5"),
    (_bad("dwell", float("inf")), "trajectory.dwell: must be finite, got inf"),
    (_bad("q0", [0.0]), "trajectory.q0: must have 2 entries, got 1"),
    (_bad("qf", [1.0, 2.0]), "trajectory.qf: only with kind = 'cubic'"),
    (
        _bad("kind", "waypoint"),
        "trajectory.kind: must be one of 'cubic', 'waypoints', 'sines', "
        "got 'waypoint' (did you mean 'waypoints'?)",
    ),
]


@pytest.mark.parametrize("scenario, message", BAD_WAYPOINTS)
def test_bad_waypoint_keys_give_one_line(scenario, message):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(scenario)
    assert str(exc.value) == message


def test_cli_bad_waypoints_exit_2_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMANDS", ["run"])
    path = tmp_path / "bad.toml"
    path.write_text(
        '[controller]\nK = 20.0\n[trajectory]\nkind = "waypoints"\n'
        "points = [[1.0, 2.0], [-0.5, 1.0]]\ndurations = [1.0, 0.0]\n"
    )
    code = cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == "adaptarm: error: trajectory.durations[1]: must be positive, got 0.0\n"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("seed", range(20))
def test_any_waypoint_sequence_is_c1_and_rests_at_its_points(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 6))
    pts = rng.uniform(-3.0, 3.0, (m, 3))
    durations = rng.uniform(0.05, 3.0, m)
    dwell = 0.0 if seed % 3 == 0 else float(rng.uniform(0.0, 2.0))
    w = Waypoints([0.0, 0.0, 0.0], pts, durations, dwell=dwell)
    Q = np.vstack([[0.0, 0.0, 0.0], pts])
    for b in w.breakpoints:  # |q_d''| <= 6 |dq| / T^2: the jump in q_d' over 2e-9 s is tiny
        lo, hi = w(b - 1e-9), w(b + 1e-9)
        np.testing.assert_allclose(lo.q_d, hi.q_d, atol=1e-7)
        np.testing.assert_allclose(lo.qd_d, hi.qd_d, atol=1e-4)
    for k in range(m):
        np.testing.assert_allclose(w(w.ends[k]).q_d, Q[k + 1], atol=1e-12)
        np.testing.assert_array_equal(w(w.ends[k]).qd_d, np.zeros(3))
        np.testing.assert_array_equal(w(w.starts[k]).qd_d, np.zeros(3))
        np.testing.assert_allclose(
            w(w.starts[k] + durations[k] / 2).q_d, (Q[k] + Q[k + 1]) / 2, atol=1e-12
        )
    np.testing.assert_array_equal(w(w.ends[-1] + 10.0).q_d, Q[-1])


@pytest.mark.parametrize(
    "traj",
    [
        Cubic([0.0, -0.5], [1.0, 2.0], 1.3),
        Cubic([-0.0, 0.25], [-0.0, -1.0], 0.7),
        Sines([0.3, 0.8], [[0.8, 0.4], [0.7]], [[0.25, 0.6], [0.35]]),
        Sines([-0.0, 0.0], [[-0.8, 0.4], []], [[0.25, 0.6], []]),
        Waypoints([0.2, -0.1], POINTS, [0.7, 1.1, 0.5], dwell=0.3),
        Waypoints([-0.0, 0.0], POINTS, [0.9, 0.6, 0.8]),
    ],
)
def test_the_start_of_a_flat_trajectory_is_its_kernels_bit_for_bit_with_no_compile(traj):
    """q_d(0) as the compiled loop's first compiled run finds it (the kernel's Python
    function) is the compiled kernel's q_d(0) bit for bit, signed zeros included, and
    evaluating it compiles nothing."""
    import numba

    from adaptarm import trajectories as T

    kernels = (T._cubic_kernel, T._sines_kernel, T._waypoints_kernel)
    before = [len(k.overloads) for k in kernels]
    with numba.core.event.install_recorder("numba:compile") as compiles:
        got = T.flat_start(T.flat_trajectory(traj))
    assert not compiles.buffer and [len(k.overloads) for k in kernels] == before
    want = traj(0.0).q_d
    assert got.dtype == want.dtype and got.shape == want.shape
    assert np.array_equal(got.view(np.int64), want.view(np.int64))  # the same bits
    with pytest.raises(ValueError, match="from Python"):
        T.flat_start(T.flat_trajectory(None))
