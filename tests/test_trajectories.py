"""Trajectories: derivatives consistent with the positions, Eq. (27) end conditions."""

import numpy as np
import pytest

from adaptarm.trajectories import Cubic, Sines


@pytest.mark.parametrize(
    "traj",
    [Cubic([0.0, -0.5], [1.0, 2.0], 1.3), Sines([0.3, 0.8], [[0.8, 0.4], [0.7]], [[0.25, 0.6], [0.35]])],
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
