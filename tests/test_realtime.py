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
from adaptarm.trajectories import Cubic, Sines, Waypoints

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]
ROOT = Path(__file__).resolve().parents[1]

SCENARIO = {
    "plant": {"input_scaling": [0.6, 0.6], "torque_limit": [25.0, 25.0]},
    "controller": {
        "K": [20.0, 20.0],
        "Ki": [5.0, 5.0],
        "gamma": 5.0,
        "initial_parameters": P_HAT0,
        "robust": {
            "kind": "projection",
            "lower": [0.5, 0.2, 0.2, 2.0, 0.5, 0.2, 0.2, 0.5],
            "upper": [2.5, 1.2, 1.0, 4.0, 2.0, 1.2, 1.0, 2.0],
        },
        "anti_windup": "conditional",
    },
    "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {
        "duration": 1.5,
        "mode": "sampled",
        "rate_hz": 1000.0,
        "substeps": 1,
        "output_dt": 1e-3,
    },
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
    res = adaptarm.simulate(SCENARIO)  # projection, anti-windup, torque limit active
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
    ctrl = Controller(
        TwoLinkPlanar.paper(),
        Cubic([0, 0], [1.0, 2.0], 1.0),
        K=1e306,
        Ki=5.0,
        Gamma=5.0,
        P_hat0=P_HAT0,
    )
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
    saved = json.loads(json.dumps(ctrl.state().to_dict()))  # through a file, say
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


def test_restore_refuses_a_checkpoint_of_another_controller_or_a_malformed_one():
    ctrl = _ctrl()
    for k in range(20):
        ctrl.step(k * 1e-3, [0.01 * k, 0.0], [0.1, 0.0])
    good = ctrl.state()
    other_scn = copy.deepcopy(SCENARIO)
    other_scn["controller"].update(K=[30.0, 30.0], gamma=2.0)
    other = Controller.from_scenario(other_scn)
    fresh = other.state()
    with pytest.raises(AdaptarmError, match="gains") as info:  # same shapes, other K and Gamma
        other.restore(good)
    assert "\n" not in str(info.value)
    _same_state(other.state(), fresh)
    slow = copy.deepcopy(SCENARIO)
    slow["simulation"].update(rate_hz=100.0, output_dt=0.01)
    with pytest.raises(AdaptarmError, match="clock"):
        Controller.from_scenario(slow).restore(good)
    fine = _ctrl()
    n_x = good.x.size
    bad = [
        ControllerState(math.nan, good.x, good.dx, good.fingerprint),
        ControllerState(math.inf, good.x, good.dx, good.fingerprint),
        ControllerState("0.02", good.x, good.dx, good.fingerprint),
        ControllerState(True, good.x, good.dx, good.fingerprint),
        ControllerState(good.t, good.x.astype(np.float32), good.dx, good.fingerprint),
        ControllerState(good.t, good.x.tolist(), good.dx, good.fingerprint),
        ControllerState(good.t, good.x, np.full(n_x, np.nan), good.fingerprint),
        ControllerState(good.t, good.x.reshape(1, -1), good.dx, good.fingerprint),
        ControllerState(good.t, good.x, good.dx, None),
        ControllerState(good.t, good.x, good.dx, "forged"),
        {"t": good.t, "x": good.x, "dx": good.dx},
    ]
    for state in bad:
        with pytest.raises(AdaptarmError) as info:
            fine.restore(state)
        assert "\n" not in str(info.value)
        assert fine.t is None
        np.testing.assert_array_equal(fine.P_hat, P_HAT0)
    d = good.to_dict()
    for key, value in [
        ("t", "0.02"),
        ("t", math.nan),
        ("x", "12"),
        ("x", [True] * n_x),
        ("fingerprint", 3),
    ]:
        broken = dict(d, **{key: value})
        with pytest.raises(AdaptarmError):
            fine.restore(ControllerState.from_dict(broken))
    with pytest.raises(AdaptarmError):
        ControllerState.from_dict({"t": 0.0})


def test_a_checkpoint_beyond_the_float_range_is_a_checkpoint_error():
    from adaptarm.realtime import CheckpointError

    ctrl = _ctrl()
    d = ctrl.state().to_dict()
    d["t"] = 0.0
    for key, value in [
        ("t", 10**400),
        ("t", -(10**400)),
        ("x", [10**400] + d["x"][1:]),
        ("dx", d["dx"][:-1] + [-(10**400)]),
    ]:
        with pytest.raises(CheckpointError, match=f"checkpoint {key} ") as info:
            ControllerState.from_dict(dict(d, **{key: value}))
        assert "\n" not in str(info.value)
    with pytest.raises(CheckpointError, match="checkpoint t "):
        ctrl.restore(ControllerState(10**400, ctrl.state().x, ctrl.state().dx, ctrl.fingerprint))
    assert ctrl.t is None


def test_restored_controller_and_checkpoints_hold_their_own_copies():
    ctrl = _ctrl()
    for k in range(20):
        ctrl.step(k * 1e-3, [0.01 * k, 0.0], [0.1, 0.0])
    saved = ctrl.state()
    x0 = saved.x.copy()
    twin = _ctrl()
    twin.restore(saved)
    saved.x[:] = 1e6  # the caller edits its checkpoint
    saved.dx[:] = 1e6
    np.testing.assert_array_equal(twin.state().x, x0)
    np.testing.assert_array_equal(
        twin.step(0.02, [0.2, 0.0], [0.1, 0.0]), ctrl.step(0.02, [0.2, 0.0], [0.1, 0.0])
    )
    snap = ctrl.state()
    kept = snap.x.copy()
    snap.x[:] = 0.0  # and a state() it was given
    np.testing.assert_array_equal(ctrl.state().x, kept)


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


def test_drift_monitor_flags_a_changed_gain_ratio_and_only_that():
    # P_hat at the limit of Eq. (24) for a plant with A = diag(0.6, 0.3) and A_hat = I:
    # P_hat = M(A_hat A^-1) P, so the shared copies give a_2 / a_1 = 0.5 where the controller
    # believes 1. Three moves in different directions excite both rows by t = 3 s, so the
    # monitor reports a ratio (a single cubic would leave row 1 unexcited: no ratio, no flag).
    moves = Waypoints([0, 0], [[1.0, 2.0], [-0.5, 1.0], [0.5, -1.0]], [1.0, 1.0, 1.0])
    ctrl = Controller(TwoLinkPlanar.paper(), moves, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0)
    arm = ctrl.model
    x0 = ctrl.state().x.copy()
    x = x0.copy()
    x[ctrl.law.slice_P_hat] = arm.parameters * arm.block_scaling(1.0 / np.array([0.6, 0.3]))
    ctrl.restore(ControllerState(3.0, x, np.zeros_like(x), ctrl.fingerprint))
    assert ctrl.excited().tolist() == [True, True]
    np.testing.assert_allclose(ctrl.ratio_estimate(), [1.0, 0.5], rtol=1e-12)
    assert ctrl.drifted(0.2).tolist() == [False, True]  # 50 % off: flagged
    assert ctrl.drifted(0.6).tolist() == [False, False]  # within a 60 % tolerance
    assert ctrl.drifted(0.2, expected_ratio=[1.0, 0.5]).tolist() == [False, False]
    assert ctrl.drifted(0.2, expected_ratio=[1.0, 0.8]).tolist() == [False, True]
    # P_hat(0) of Eq. (28), its copies equal: no drift, though both rows are excited
    ctrl.restore(ControllerState(3.0, x0, np.zeros_like(x0), ctrl.fingerprint))
    assert ctrl.excited().tolist() == [True, True]
    assert ctrl.drifted(0.05).tolist() == [False, False]
    # the same P_hat before any row was excited: no estimate, so nothing is flagged
    ctrl.restore(ControllerState(0.0, x, np.zeros_like(x), ctrl.fingerprint))
    assert ctrl.excited().tolist() == [False, False]
    assert ctrl.drifted(0.2).tolist() == [False, False]


def test_excitation_and_ratio_cost_is_bounded_by_the_window_not_by_the_clock(monkeypatch):
    import adaptarm.analysis.excitation as ex

    spans = []
    real = ex.trajectory_excitation

    def spy(trajectory, model, t_end, *, t_start=0.0, **kw):
        spans.append(t_end - t_start)
        return real(trajectory, model, t_end, t_start=t_start, **kw)

    monkeypatch.setattr(ex, "trajectory_excitation", spy)
    sines = Sines([0.2, 0.5], [[0.5, 0.3], [0.4, 0.2]], [[0.3, 0.7], [0.5, 1.1]])
    window = ex.DEFAULT_WINDOW

    def started_at(t0):
        ctrl = Controller(TwoLinkPlanar.paper(), sines, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0)
        ref = sines(t0)
        ctrl.step(t0, ref.q_d, ref.qd_d)
        return ctrl

    # the sines excite every long enough window alike: what a controller started at 4 windows
    # finds is what one on a Unix-time clock, or resumed late, finds
    expected = started_at(4.0 * window).excited()
    for t0 in (1.7e9, 1e5):
        ctrl = started_at(t0)
        np.testing.assert_array_equal(ctrl.excited(), expected)
        assert ctrl.ratio_estimate().shape == (2,)
        ctrl.resume(t0 + 3600.0)  # an hour later
        np.testing.assert_array_equal(ctrl.excited(), expected)
    assert max(spans) <= 2.0 * window + 1e-6


# ------------------------------------------------------------------ the guard of a real robot
def _plain(**kw):
    # the compiled path applies (no robust modification, no anti-windup)
    return Controller(
        TwoLinkPlanar.paper(),
        Cubic([0, 0], [1.0, 2.0], 1.0),
        K=20.0,
        Ki=5.0,
        Gamma=5.0,
        P_hat0=P_HAT0,
        **kw,
    )


def _same_state(a, b):
    assert a.t == b.t
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.dx, b.dx)


def _python(**kw):
    # projection and anti-windup have kernels too: switch the compiled step off to test the
    # Python path
    ctrl = Controller.from_scenario(SCENARIO, **kw)
    ctrl._fast = None
    return ctrl


@pytest.mark.parametrize("make", [_python, _plain], ids=["python", "compiled"])
def test_a_clock_glitch_is_refused_and_resume_goes_on_without_integrating_the_gap(make):
    ctrl = make()
    assert (ctrl._fast is None) == (make is _python)
    assert ctrl.max_dt == pytest.approx(5e-3)  # 5 periods at 1 kHz
    y = np.array([0.01, -0.02, 0.3, 0.1])
    ctrl.step(0.0, y[:2], y[2:])
    ctrl.step(1e-3, y[:2], y[2:])
    before = ctrl.state()
    for t in (1e9, 1e-3 + 5.1e-3, 1e-3):  # glitch, a late sample, a repeat
        with pytest.raises(MeasurementError, match="max_dt|the time of") as info:
            ctrl.step(t, y[:2], y[2:])
        assert "\n" not in str(info.value)
        _same_state(ctrl.state(), before)
    tau = ctrl.step(1e-3 + 5e-3, y[:2], y[2:])  # max_dt itself is accepted
    assert np.all(np.abs(tau) < 100.0)
    # a pause: refused, then resumed explicitly; the estimate is kept, nothing is integrated
    held = ctrl.state()
    with pytest.raises(MeasurementError):
        ctrl.step(30.0, y[:2], y[2:])
    ctrl.resume(30.0)
    tau = ctrl.step(30.0, y[:2], y[2:])
    np.testing.assert_array_equal(ctrl.P_hat, held.x[ctrl.law.slice_P_hat])
    np.testing.assert_array_equal(ctrl.state().x, held.x)
    # which is the torque of a controller that starts from that state at t = 30 s
    twin = make()
    twin.restore(ControllerState(None, held.x, np.zeros_like(held.x), twin.fingerprint))
    np.testing.assert_array_equal(tau, twin.step(30.0, y[:2], y[2:]))
    with pytest.raises(MeasurementError):  # only once: then time must advance
        ctrl.step(30.0, y[:2], y[2:])
    ctrl.step(30.001, y[:2], y[2:])


def test_max_dt_follows_the_rate_and_can_be_set():
    scn = copy.deepcopy(SCENARIO)
    scn["simulation"].update(rate_hz=100.0, output_dt=0.01)
    assert Controller.from_scenario(scn).max_dt == pytest.approx(0.05)
    assert Controller.from_scenario(SCENARIO, max_dt=0.2).max_dt == 0.2
    assert _plain(rate_hz=250.0).max_dt == pytest.approx(0.02)
    free = _plain(max_dt=math.inf)
    free.step(0.0, [0.0, 0.0], [0.0, 0.0])
    assert np.all(np.isfinite(free.step(0.5, [0.0, 0.0], [0.0, 0.0])))
    for bad in (0.0, -1.0, math.nan, "1", True):
        with pytest.raises(AdaptarmError):
            _plain(max_dt=bad)


@pytest.mark.parametrize("make", [_ctrl, _plain], ids=["python", "compiled"])
@pytest.mark.parametrize(
    "t, q, qd",
    [
        (5e-3, [1e300, 0.0], [0.0, 0.0]),  # finite, but no robot's
        (5e-3, [0.0, 0.0], [0.0, -2e6]),
        (5e-3, "12", [0.0, 0.0]),  # NumPy would make [1.0, 2.0]
        (5e-3, [0.0, 0.0], b"12"),
        (True, [0.0, 0.0], [0.0, 0.0]),  # NumPy would make 1.0
        (5e-3 + 0j, [0.0, 0.0], [0.0, 0.0]),
        ("0.005", [0.0, 0.0], [0.0, 0.0]),
        (np.array([5e-3]), [0.0, 0.0], [0.0, 0.0]),
        (5e-3, [True, False], [0.0, 0.0]),
        (5e-3, np.array([True, False]), [0.0, 0.0]),
        (5e-3, [0.0, 0.0], [1j, 0.0]),
        (5e-3, [0.0, 0.0], np.array([0.0, 1.0 + 0j])),
        (5e-3, np.array([0.0, 0.0], dtype=object), [0.0, 0.0]),
        (5e-3, [[0.0], [0.0]], [0.0, 0.0]),
        (5e-3, np.zeros((2, 1)), [0.0, 0.0]),
        (5e-3, [0.0, None], [0.0, 0.0]),
        (5e-3, {0: 0.0, 1: 0.0}, [0.0, 0.0]),
        (5e-3, [10**400, 0], [0.0, 0.0]),
        (10**400, [0.0, 0.0], [0.0, 0.0]),
        (5e-3, np.array([1e4000, 0.0], dtype=np.longdouble), [0.0, 0.0]),
    ],
    ids=[
        "q-1e300",
        "qd-2e6",
        "q-str",
        "qd-bytes",
        "t-bool",
        "t-complex",
        "t-str",
        "t-array",
        "q-bools",
        "q-bool-array",
        "qd-complex",
        "qd-complex-array",
        "q-object-array",
        "q-nested",
        "q-column",
        "q-None",
        "q-dict",
        "q-huge-int",
        "t-huge-int",
        "q-longdouble-inf",
    ],
)
def test_only_real_finite_plausible_numbers_are_measurements(make, t, q, qd):
    ctrl = make()
    y = np.array([0.01, -0.02, 0.3, 0.1])
    for k in range(5):
        ctrl.step(k * 1e-3, y[:2], y[2:])
    before = ctrl.state()
    with pytest.raises(MeasurementError) as info:
        ctrl.step(t, q, qd)
    assert "\n" not in str(info.value)
    _same_state(ctrl.state(), before)


@pytest.mark.parametrize("make", [_ctrl, _plain], ids=["python", "compiled"])
def test_numpy_numbers_are_measurements(make):
    y = np.array([0.01, -0.02, 0.3, 0.1])
    forms = [
        lambda t: (t, y[:2], y[2:]),  # the reference
        lambda t: (np.float64(t), list(y[:2]), tuple(y[2:])),
        lambda t: (np.longdouble(t), [np.float64(v) for v in y[:2]], y[2:].astype(np.longdouble)),
        lambda t: (t, np.array([0.0, 1.0, *y[:2]])[2:], np.array([y[2], 9.0, y[3]])[::2]),
        # strides
        lambda t: (t, np.array([y[1], y[0]])[::-1], np.array([[y[2], 0.0], [y[3], 0.0]])[:, 0]),
    ]
    ctrls = [make() for _ in forms]
    for k in range(4):
        taus = [c.step(*f(k * 1e-3)) for c, f in zip(ctrls, forms, strict=True)]
        for tau in taus[1:]:
            np.testing.assert_array_equal(tau, taus[0])
    for t, q, qd in [  # integers: exact in float64
        (np.int64(0), np.array([0, 1], dtype=np.int32), [np.int64(0), 1]),
        (0, [0, np.float32(0.5)], np.array([0.25, 0.5], dtype=np.float32)),
        (np.uint8(0), np.array([0, 1], dtype=np.uint16), [np.int8(-1), 0]),
    ]:
        c, ref = make(), make()
        np.testing.assert_array_equal(
            c.step(t, q, qd), ref.step(0.0, np.asarray(q, float), np.asarray(qd, float))
        )


def test_plausibility_bounds_on_q_and_qd():
    ctrl = _plain(q_bounds=([-1.0, -2.0], [1.0, 2.0]), qd_limit=3.0)
    ctrl.step(0.0, [0.9, -1.9], [2.9, -2.9])
    before = ctrl.state()
    for q, qd, word in [
        ([1.1, 0.0], [0.0, 0.0], "q\\[0\\]"),
        ([0.0, -2.5], [0.0, 0.0], "q\\[1\\]"),
        ([0.0, 0.0], [0.0, -3.5], "qd\\[1\\]"),
    ]:
        with pytest.raises(MeasurementError, match=word):
            ctrl.step(1e-3, q, qd)
        _same_state(ctrl.state(), before)
    for bad in ((1.0, -1.0), (0.0,), ([0.0, math.nan], 1.0), "ab"):
        with pytest.raises(AdaptarmError):
            _plain(q_bounds=bad)
    for bad in (0.0, -1.0, [1.0, 2.0, 3.0], "3"):
        with pytest.raises(AdaptarmError):
            _plain(qd_limit=bad)


@pytest.mark.parametrize("make", [_python, _plain], ids=["python", "compiled"])
def test_concurrent_steps_take_turns_and_integrate_each_interval_once(make):
    import itertools
    import sys
    import threading

    ctrl = make(max_dt=math.inf)
    clock = itertools.count(1)
    accepted = [[], []]
    q, qd = np.array([0.01, -0.02]), np.array([0.3, 0.1])

    def loop(me):
        for _ in range(3000):
            t = next(clock) * 1e-4
            try:
                ctrl.step(t, q, qd)
            except MeasurementError:  # overtaken by the other thread: refused
                continue
            accepted[me].append(t)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        threads = [threading.Thread(target=loop, args=(k,)) for k in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=120)
    finally:
        sys.setswitchinterval(old)
    times = sorted(accepted[0] + accepted[1])
    assert len(times) > 100 and ctrl.t == times[-1]  # the clock never went back
    twin = make(max_dt=math.inf)  # the accepted steps, one after the other
    for t in times:
        twin.step(t, q, qd)
    _same_state(ctrl.state(), twin.state())


@pytest.mark.parametrize("make", [_python, _plain], ids=["python", "compiled"])
def test_copies_and_pickles_have_their_own_state_and_go_on_like_the_original(make):
    import pickle

    ctrl = make()
    for k in range(10):
        ctrl.step(k * 1e-3, [0.01 * k, 0.0], [0.1, 0.0])
    copies = [copy.copy(ctrl), copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))]
    held = ctrl.state()
    for other in copies:
        _same_state(other.state(), held)
        assert other.fingerprint == ctrl.fingerprint
    for k in range(10, 20):  # stepping a copy leaves the original alone
        for other in copies:
            other.step(k * 1e-3, [0.01 * k, 0.0], [0.1, 0.0])
        _same_state(ctrl.state(), held)
    for k in range(10, 20):  # which then goes the same way
        ctrl.step(k * 1e-3, [0.01 * k, 0.0], [0.1, 0.0])
    for other in copies:
        _same_state(other.state(), ctrl.state())
    # a resumed controller: its copy accepts the resume time too
    ctrl.resume(50.0)
    again = pickle.loads(pickle.dumps(ctrl))
    np.testing.assert_array_equal(
        again.step(50.0, [0.1, 0.0], [0.0, 0.0]), ctrl.step(50.0, [0.1, 0.0], [0.0, 0.0])
    )


def test_urdf_joint_limits_are_the_default_position_bounds():
    from adaptarm.models import get_model

    panda = get_model("panda")
    lo, hi = panda.joint_limits
    assert lo.shape == hi.shape == (7,) and np.all(lo < hi)
    assert lo[3] == pytest.approx(-3.0718) and hi[3] == pytest.approx(-0.0698)
    with pytest.raises(ValueError):
        lo[0] = 0.0
    assert get_model("double-pendulum").joint_limits is None  # its URDF gives none
    assert not hasattr(TwoLinkPlanar.paper(), "joint_limits")
    scn = {
        "robot": {"model": "panda"},
        "controller": {"K": 10.0},
        "trajectory": {
            "kind": "cubic",
            "q0": [0, 0, 0, -1.5, 0, 1.5, 0],
            "qf": [0, 0, 0, -1.5, 0, 1.5, 0],
            "tf": 1.0,
        },
    }
    ctrl = Controller.from_scenario(scn)
    np.testing.assert_array_equal(ctrl.q_bounds[0], lo)
    q = np.array([0, 0, 0, -1.5, 0, 1.5, 0.0])
    assert np.all(np.isfinite(ctrl.step(0.0, q, np.zeros(7))))
    with pytest.raises(MeasurementError, match="q\\[3\\]"):
        ctrl.step(1e-3, np.zeros(7), np.zeros(7))  # joint 4 of a Panda cannot be at 0
    free = Controller.from_scenario(scn, q_bounds=(-np.inf, np.inf))
    assert np.all(np.isfinite(free.step(0.0, np.zeros(7), np.zeros(7))))


def _load_example():
    spec = importlib.util.spec_from_file_location(
        "realtime_loop", ROOT / "examples" / "realtime_loop.py"
    )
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
    plant = FaultyPlant(
        AnalyticPlant(arm, [0.6, 0.6]),
        input_scaling_change=InputScalingChange("step", 0.5, [0.3, 0.6]),
    )
    law = Controller(arm, traj, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=ex.P_HAT0).law
    res = simulate_sampled(
        plant, law, traj, duration=1.0, rate_hz=1000.0, substeps=4, initial_qd=traj(0.0).qd_d
    )
    np.testing.assert_allclose(out["q"], res.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["tau"], res.tau, rtol=0, atol=1e-7)
    np.testing.assert_allclose(out["P_hat"], res.P_hat, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "traj",
    [
        Cubic([0.1, -0.2], [1.0, 2.0], 0.04),
        Waypoints([0.0, 0.0], [[0.5, 1.0], [0.2, -0.3]], [0.02, 0.015], dwell=0.005),
        Sines([0.3, 0.8], [[0.8, 0.4], [0.7]], [[2.5, 6.0], [3.5]]),
    ],
    ids=["cubic", "waypoints", "sines"],
)
def test_the_reference_evaluated_in_the_compiled_step_is_the_trajectorys(traj):
    # the compiled step evaluates these classes itself; a wrapper (any callable) goes through
    # Python: both must give the same torques and states over moves, dwells and the hold
    ctrls = [
        Controller(TwoLinkPlanar.paper(), tr, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0)
        for tr in (traj, lambda t: traj(t))
    ]
    assert all(c._fast is not None for c in ctrls)
    rng = np.random.default_rng(3)
    for k in range(60):
        q, qd = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)
        a, b = (c.step(k * 1e-3, q, qd) for c in ctrls)
        np.testing.assert_array_equal(a, b)
    _same_state(ctrls[0].state(), ctrls[1].state())
