"""The error filter H(s) of Eq. (2): realisation, and rejection of filters the theory excludes."""

import numpy as np
import pytest

from adaptarm.control.filters import ErrorFilter
from adaptarm.errors import ModelError


def _inverse_from_realisation(f: ErrorFilter, i: int, s: complex) -> complex:
    """H_i^-1(s) = s + c_i + C_f (sI - A_f)^-1 B_f restricted to channel i."""
    val = s + f.c[i]
    if f.order:
        res = f.C_f @ np.linalg.solve(s * np.eye(f.order) - f.A_f, f.B_f)
        val += res[i, i]
        # diagonal: no cross-coupling between channels
        off = res[i].copy()
        off[i] = 0
        assert np.allclose(off, 0)
    return val


def test_first_order_is_e_dot_plus_lambda_e():
    f = ErrorFilter.first_order([3.0, 7.0], 2)
    e, ed = np.array([0.1, -0.2]), np.array([1.0, 2.0])
    # measurement q = q_d - e, q' = q_d' - e'
    sig, _ = f.signals(-e, -ed, (np.zeros(2), np.zeros(2), np.zeros(2)), np.zeros(0))
    np.testing.assert_allclose(sig[2], ed + [0.3, -1.4])
    assert f.order == 0


def test_general_filter_realises_den_over_num():
    num = [[1.0, 2.0], [1.0]]
    den = [[1.0, 4.0, 3.0], [1.0, 6.0]]
    f = ErrorFilter.transfer_functions(num, den)
    assert f.order == 1
    rng = np.random.default_rng(0)
    for s in rng.normal(size=5) + 1j * rng.normal(size=5):
        for i in range(2):
            expected = np.polyval(den[i], s) / np.polyval(num[i], s)
            assert abs(_inverse_from_realisation(f, i, s) - expected) < 1e-10 * abs(expected)


def test_general_filter_reference_needs_no_acceleration():
    """q_r'' from the filter equals the time derivative of q_r' along a signal (finite diff)."""
    f = ErrorFilter.transfer_functions([[1.0, 2.0]], [[1.0, 4.0, 3.0]])
    h = 1e-6
    t0 = 0.4
    e_fn = lambda t: np.array([np.sin(3 * t)])  # noqa: E731
    ed_fn = lambda t: np.array([3 * np.cos(3 * t)])  # noqa: E731
    x = np.array([0.37])
    qd_d = lambda t: np.array([np.cos(t)])  # noqa: E731
    qdd_d = lambda t: np.array([-np.sin(t)])  # noqa: E731

    def reference(t, x_f):
        """(q_r', q_r'', x_f') for the error e_fn: q = q_d - e, q' = q_d' - e' (q_d = 0)."""
        sig, dx_f = f.signals(-e_fn(t), qd_d(t) - ed_fn(t), (np.zeros(1), qd_d(t), qdd_d(t)), x_f)
        return sig[3], sig[4], dx_f

    qr_d0, qr_dd0, xdot = reference(t0, x)
    qr_d1, _, _ = reference(t0 + h, x + h * xdot)
    qr_dm, _, _ = reference(t0 - h, x - h * xdot)
    np.testing.assert_allclose((qr_d1 - qr_dm) / (2 * h), qr_dd0, rtol=1e-6)


@pytest.mark.parametrize(
    "num, den, match",
    [
        ([[1.0]], [[1.0]], "relative degree 1"),
        ([[1.0]], [[1.0, 2.0, 1.0]], "relative degree 1"),
        ([[1.0, 1.0]], [[1.0, 1.0]], "relative degree 1"),
        ([[1.0]], [[1.0, -2.0]], "poles"),
        ([[1.0, -1.0]], [[1.0, 3.0, 2.0]], "zeros"),
        ([[2.0]], [[1.0, 5.0]], "high-frequency gain"),
    ],
)
def test_rejects_filters_outside_theory(num, den, match):
    with pytest.raises(ModelError, match=match):
        ErrorFilter.transfer_functions(num, den)


def test_rejects_non_positive_lambda():
    with pytest.raises(ModelError, match="lambda"):
        ErrorFilter.first_order(0.0, 2)


def test_equal_filter_tables_give_each_controller_a_filter_of_its_own():
    """A filter table equal to one validated before is not built again, but each scenario's
    controller still owns its filter: changing one in place leaves the other as it was; a
    wrong table is refused each time it is given."""
    from adaptarm.errors import ScenarioError
    from adaptarm.scenario import build, load_scenario

    def scenario(filt):
        return {
            "controller": {"K": 20.0, "Ki": 10.0, "gamma": 0.5, "filter": filt},
            "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 2.0},
            "simulation": {"duration": 1.0},
        }

    from adaptarm.scenario import schema

    table = {"lambda": [3.0, 7.0]}
    first = build(load_scenario(scenario(table))).controller
    assert schema._FILTERS.get((2, repr(table))) is not None  # (remembered)
    second = build(load_scenario(scenario(table))).controller
    assert first.filter is not second.filter
    for name in ("c", "A_f", "B_f", "C_f"):
        a, b = getattr(first.filter, name), getattr(second.filter, name)
        assert a is not b and np.array_equal(a, b) and a.flags.writeable
    first.filter.c[:] = 99.0
    again = build(load_scenario(scenario(table))).controller
    np.testing.assert_array_equal(again.filter.c, second.filter.c)
    assert again.filter.c[0] != 99.0
    for _ in range(2):
        with pytest.raises(ScenarioError, match="controller.filter"):
            load_scenario(scenario({"lambda": -1.0}))
