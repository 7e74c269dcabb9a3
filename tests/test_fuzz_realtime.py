"""Property-based test of ``Controller.step``: whatever the loop passes (clock glitches, NaN, inf,
huge values, time going backwards, strings, booleans, complex numbers, nested lists, wrong
lengths, any dtype), each call either returns a finite torque within the torque limit or raises
an adaptarm error (MeasurementError, ControllerFault), never another exception, and a refused
call leaves the controller exactly as it was."""

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from adaptarm.errors import AdaptarmError
from adaptarm.models import TwoLinkPlanar
from adaptarm.realtime import MEASUREMENT_LIMIT, Controller, ControllerFault
from adaptarm.trajectories import Cubic
from test_realtime import P_HAT0, SCENARIO

LIMIT = 25.0  # N m, the torque limit of both controllers

CONTROLLERS = {
    # robust projection and anti-windup: the NumPy step
    "python": Controller.from_scenario(SCENARIO),
    # the compiled step
    "compiled": Controller(
        TwoLinkPlanar.paper(),
        Cubic([0, 0], [1.0, 2.0], 1.0),
        K=20.0,
        Ki=5.0,
        Gamma=5.0,
        P_hat0=P_HAT0,
        torque_limit=[LIMIT, LIMIT],
    ),
}

wild_floats = st.one_of(
    st.floats(-3.0, 3.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 1e-300, 5e5, -2e6, np.nan, np.inf, -np.inf]),
)
scalars = st.one_of(
    wild_floats,
    st.integers(-(10**400), 10**400),
    st.booleans(),
    st.complex_numbers(max_magnitude=1e3),
    st.text(max_size=3),
    st.none(),
    wild_floats.map(np.float32),
    wild_floats.map(np.longdouble),
    st.integers(-5, 5).map(np.int64),
    st.booleans().map(np.bool_),
)
dtypes = st.sampled_from(
    [
        np.float64,
        np.float32,
        np.longdouble,
        np.int32,
        np.uint8,
        np.bool_,
        np.complex128,
        object,
        "U3",
    ]
)


@st.composite
def arrays(draw):
    dtype = draw(dtypes)
    shape = draw(st.sampled_from([(2,), (2,), (2,), (), (1,), (3,), (2, 1), (0,)]))
    if dtype in (object, "U3"):
        return np.array(draw(st.lists(scalars, min_size=2, max_size=2)), dtype=dtype)
    if np.dtype(dtype).kind in "biuc":
        return draw(
            hnp.arrays(dtype, shape, elements=hnp.from_dtype(np.dtype(dtype), allow_nan=True))
        )
    # the wild floats drawn in float64 and cast (float32 rounds them, 1e300 becomes inf):
    # hypothesis itself refuses elements that the dtype cannot hold exactly
    wide = draw(hnp.arrays(np.float64, shape, elements=wild_floats))
    with np.errstate(over="ignore", under="ignore"):
        return wide.astype(dtype)


plausible = st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2)


def _mostly(usual, other, share=8):
    """``usual`` in ``share`` of 10 draws, else ``other``."""
    return st.integers(0, 9).flatmap(lambda k: usual if k < share else other)


wild_vectors = st.one_of(
    # nearly a measurement: two entries, one of them perhaps a bool, a string, a complex, ...
    st.lists(_mostly(st.floats(-3.0, 3.0), scalars, 5), min_size=2, max_size=2),
    # plausible values in any dtype (bool, complex, object, strings, ...)
    st.tuples(dtypes, plausible).map(lambda d: np.array(d[1]).astype(d[0])),
    st.lists(scalars, min_size=0, max_size=4),
    st.lists(st.lists(st.floats(-1, 1), max_size=2), min_size=2, max_size=2),
    arrays(),
    st.text(max_size=3),
    scalars,
)
# usually a plausible measurement (so that runs of accepted steps build up a state), else garbage
vectors = _mostly(st.one_of(plausible.map(np.array), plausible), wild_vectors)
# the time of the next call: usually a sample period on, else a glitch, the right time in the
# wrong type, or a raw scalar
glitch = st.one_of(
    st.sampled_from(
        [0.0, -1e-3, 4.99e-3, 5e-3, 5.01e-3, 1e9, -1e9, 1e300, np.nan, np.inf, -np.inf]
    ),
    st.floats(-1.0, 1.0),
)
TYPED = {
    "float32": np.float32,
    "longdouble": np.longdouble,
    "float64": np.float64,
    "complex": complex,
    "str": str,
    "bool": bool,
    "array": lambda t: np.array([t]),
    "0-d array": np.array,
    "int": lambda t: int(round(t)),
}
typed = st.sampled_from(sorted(TYPED))
advance = _mostly(st.just(1e-3), st.one_of(glitch, typed, st.tuples(scalars)))
calls = st.lists(
    st.tuples(advance, vectors, vectors, st.integers(0, 9).map(lambda k: k == 0)),
    min_size=1,
    max_size=15,
)


def _real(v) -> bool:
    return isinstance(v, (float, int, np.floating, np.integer)) and not isinstance(v, bool)


def _finite_float(v, bound=np.inf):
    """float(v) if it is a finite real within +-bound, else None (the oracle, not the code)."""
    if not _real(v):
        return None
    try:
        f = float(v)
    except OverflowError:
        return None
    return f if np.isfinite(f) and abs(f) <= bound else None


def _is_measurement(v) -> bool:
    """Two real numbers, finite and within +-MEASUREMENT_LIMIT: a list/tuple of real scalars
    or a real NumPy array of shape (2,)."""
    if isinstance(v, (list, tuple)):
        return len(v) == 2 and all(_finite_float(e, MEASUREMENT_LIMIT) is not None for e in v)
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "fiu" or v.shape != (2,):
            return False
        with np.errstate(over="ignore"):
            f = v.astype(float)
        return bool(np.all(np.abs(f) <= MEASUREMENT_LIMIT))
    return False


def _snapshot(ctrl):
    s = ctrl.state()
    return s.t, s.x.copy(), s.dx.copy()


def _unchanged(ctrl, before):
    t, x, dx = _snapshot(ctrl)
    assert t == before[0] or (t is None and before[0] is None)
    np.testing.assert_array_equal(x, before[1])
    np.testing.assert_array_equal(dx, before[2])


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
@pytest.mark.parametrize("which", sorted(CONTROLLERS))
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=calls)
def test_step_returns_a_safe_torque_or_an_adaptarm_error(which, sequence):
    ctrl = CONTROLLERS[which]
    ctrl.reset()
    clock, resumed, accepted = 0.0, False, 0
    for when, q, qd, resume in sequence:
        # a time: the loop's clock advanced (by a period or a glitch), or a raw scalar
        if isinstance(when, tuple):
            t = when[0]
        elif isinstance(when, str):
            t = TYPED[when](clock + 1e-3)
        else:
            t = clock + when
        if resume and isinstance(t, float) and np.isfinite(t):
            ctrl.resume(t)  # the loop's explicit way on after a pause
            resumed = True
        before = _snapshot(ctrl)
        tf = _finite_float(t)
        last = before[0]
        valid = (
            tf is not None
            and _is_measurement(q)
            and _is_measurement(qd)
            and (last is None or 0.0 < tf - last <= ctrl.max_dt or (resumed and tf == last))
        )
        try:
            tau = ctrl.step(t, q, qd)
        except AdaptarmError as exc:
            # refused: only what is not a measurement, or a fault of the law; nothing changed
            assert not valid or isinstance(exc, ControllerFault), f"refused a valid call: {exc}"
            assert "\n" not in str(exc)
            _unchanged(ctrl, before)
            continue
        assert valid, f"accepted t={t!r}, q={q!r}, qd={qd!r}"
        assert type(tau) is np.ndarray and tau.dtype == np.float64 and tau.shape == (2,)
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= LIMIT)
        assert ctrl.t == tf
        assert np.all(np.isfinite(ctrl.state().x)) and np.all(np.isfinite(ctrl.state().dx))
        clock, resumed, accepted = tf, False, accepted + 1
    event(f"steps accepted: {min(accepted, 5)}{'+' if accepted >= 5 else ''}")
