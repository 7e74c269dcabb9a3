"""Integrator checks: the sampled loop's held-torque RK4 has order four; breakpoints are split."""

import numpy as np
import scipy.integrate

from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.simulation import segments
from adaptarm.simulation.sampled import rk4_hold


def test_rk4_hold_converges_with_order_four():
    plant = AnalyticPlant(TwoLinkPlanar.paper(), [0.6, 0.8])
    tau = np.array([5.0, -2.0])
    y0 = np.array([0.3, -0.5, 1.0, 2.0])
    exact = scipy.integrate.solve_ivp(
        lambda t, y: np.concatenate((y[2:], plant.acceleration(t, y[:2], y[2:], tau))),
        (0.0, 0.2), y0, method="DOP853", rtol=1e-13, atol=1e-13,
    ).y[:, -1]
    errs = [np.abs(rk4_hold(plant, 0.0, 0.2, y0, tau, m) - exact).max() for m in (4, 8, 16, 32)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7) and np.all(orders < 4.3), orders


def test_segments_split_at_breakpoints_inside_horizon():
    assert segments(5.0, (1.0,), (3.0, 7.0, 0.0)) == [(0.0, 1.0), (1.0, 3.0), (3.0, 5.0)]
    assert segments(2.0) == [(0.0, 2.0)]
