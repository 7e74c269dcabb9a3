"""Integrator checks: the sampled loop's held-torque RK4 has order four; breakpoints are split."""

import numpy as np
import pytest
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
        (0.0, 0.2),
        y0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    ).y[:, -1]
    errs = [np.abs(rk4_hold(plant, 0.0, 0.2, y0, tau, m) - exact).max() for m in (4, 8, 16, 32)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7) and np.all(orders < 4.3), orders


def test_segments_split_at_breakpoints_inside_horizon():
    assert segments(5.0, (1.0,), (3.0, 7.0, 0.0)) == [(0.0, 1.0), (1.0, 3.0), (3.0, 5.0)]
    assert segments(2.0) == [(0.0, 2.0)]


@pytest.mark.slow
def test_python_and_compiled_rk4_hold_step_alike():
    """The Python sampled loop's RK4 with the torque held is the compiled loop's: over the same
    stage accelerations (the compiled plant's, behind a Python plant with a torque limit, a
    ramp of A and a sine disturbance) the two give the same state bit for bit."""
    from adaptarm.models.kernels import kernels_for, pack_geometry
    from adaptarm.plants.faults import Disturbance, FaultyPlant, InputScalingChange
    from adaptarm.simulation.compiled.engine import loop_module

    arm = TwoLinkPlanar.paper()
    ks = kernels_for(arm)
    loop = loop_module(ks)
    geom = pack_geometry(ks.geometry(arm))
    faults = dict(
        torque_limit=[4.0, 3.0],
        disturbance=Disturbance("sine", [0.5, -0.3], 2.0),
        input_scaling_change=InputScalingChange("ramp", 0.0, [0.3, 0.5], 1.0),
    )
    pa = FaultyPlant(AnalyticPlant(arm, [0.6, 0.8]), **faults).arrays()
    n = 2
    W, M = np.empty((11, n)), np.empty((3, n, n))  # the compiled RK4's workspace
    Wp, Mp = np.empty((3, n)), np.empty((3, n, n))  # the Python plant's

    class LoopPhysics(AnalyticPlant):
        def acceleration_of_joint_torque(self, t, q, qd, u):
            out = np.empty(n)
            assert loop.plant_derivative(
                q,
                qd,
                u,
                geom,
                pa.P,
                False,
                pa.fric_P,
                pa.fric_cols,
                1.0,
                Mp[0],
                Mp[1],
                Wp[0],
                Mp[2],
                Wp[1],
                Wp[2],
                out,
            )
            return out

    plant = FaultyPlant(LoopPhysics(arm, [0.6, 0.8]), **faults)
    tau = np.array([5.0, -4.0])
    y = np.array([0.3, -0.5, 1.0, 2.0])
    for a, b, m in ((0.1, 0.2, 3), (0.35, 0.4, 1), (0.9, 1.3, 8)):
        q, qd = y[:n].copy(), y[n:].copy()
        assert loop.rk4_hold(
            q,
            qd,
            tau,
            a,
            b,
            m,
            geom,
            pa,
            pa.P,
            *W[:6],
            M[0],
            M[1],
            W[6],
            M[2],
            W[7],
            W[8],
            W[9],
            W[10],
        )
        y_py = rk4_hold(plant.piece(a, b), a, b, y, tau, m)
        np.testing.assert_array_equal(y_py, np.concatenate((q, qd)))
        y = y_py
