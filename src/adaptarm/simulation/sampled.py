"""Sampled-data closed loop: the controller runs at a fixed rate with zero-order hold and
integrates its own states in discrete time; the plant is integrated accurately between samples.

At each sample t_k = k h (h = 1 / rate):

1. the controller reads the measurement (q_k, q'_k) and the reference at t_k;
2. it computes tau_k and its state derivative f(t_k, ...), then updates its state by one
   forward-Euler step, x_{k+1} = x_k + h f (as an embedded implementation does);
3. the plant is integrated over [t_k, t_{k+1}] with tau_k held, by ``substeps`` classical RK4
   steps (split where the plant has a breakpoint inside the interval). The held torque makes
   the plant's right-hand side smooth on each interval, so fixed-step RK4 keeps its fourth
   order; trajectory breakpoints only matter at the samples themselves.

With a :class:`~adaptarm.plants.faults.Sensor` the controller sees the sensor's measurement
(noise, quantisation, differentiated velocity, delay) instead of the true state in step 1, and
after the Euler update of step 2 the controller's ``post_update`` hook runs (robust projection
clips P_hat to its box there, so the box holds at every sample). Torque limits, disturbances and
a changing A belong to the plant (:class:`~adaptarm.plants.faults.FaultyPlant`).
"""

from __future__ import annotations

import numpy as np

from ..control.base import Controller
from ..control.kernels import all_finite_jit, euler_update_jit
from ..errors import SimulationError
from ..models.base import RobotModel
from ..plants.base import Plant
from ..plants.dynamics import zoh_rk4
from ..trajectories import Trajectory
from . import progress
from .continuous import WallClock, assemble_result
from .result import Result


def _plant_stage(t, stage, q, qd, tau, plant, out):
    """The stage acceleration of :func:`~adaptarm.plants.dynamics.zoh_rk4` for any plant:
    ``plant.acceleration`` (its actuators' u included) into ``out``."""
    out[:] = plant.acceleration(t, q, qd, tau)
    return True


#: the RK4 steps with tau held: the source the compiled loop compiles, run here as Python
_rk4_steps = zoh_rk4(_plant_stage)


def rk4_hold(plant: Plant, a: float, b: float, y: np.ndarray, tau: np.ndarray, substeps: int):
    """Integrate the plant from a to b with torque ``tau`` held: ``substeps`` RK4 steps
    (:func:`adaptarm.plants.dynamics.zoh_rk4`, the compiled loop's steps, over
    ``plant.acceleration``). Returns the new y = [q, q']."""
    n = plant.dof
    y = np.array(y, dtype=float)
    W = np.empty((6, n))
    _rk4_steps(y[:n], y[n:], tau, a, b, substeps, plant, W[0], W[1], W[2], W[3], W[4], W[5])
    return y


def sample_plan(duration: float, rate_hz: float, output_dt: float) -> tuple[int, int, float]:
    """Number of samples, samples per output point, and the sample period h (every sampled
    engine, the compiled loop and the batch runner plan their samples here)."""
    h = 1.0 / rate_hz
    n_samples = int(round(duration * rate_hz))
    if abs(n_samples * h - duration) > 1e-9 * max(1.0, duration):
        raise SimulationError(
            f"duration {duration} s is not a whole number of samples at {rate_hz} Hz"
        )
    every = max(1, int(round(output_dt * rate_hz)))
    return n_samples, every, h


def sample_times(n_samples: int, h: float) -> np.ndarray:
    """The sample instants t_k = k h, k = 0..n_samples."""
    return np.arange(n_samples + 1) * h


def discrete_update(controller: Controller, x: np.ndarray, dx: np.ndarray, h: float) -> np.ndarray:
    """x_{k+1} = x_k + h x' (kernel ``euler_update``), then the law's ``post_update`` (the
    projection clip): the controller's update of the sampled loop and the real-time step."""
    x_new = np.empty_like(x)
    euler_update_jit(x, dx, h, x_new)
    controller.post_update(x_new)
    return x_new


def simulate_sampled(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    *,
    duration: float,
    rate_hz: float = 1000.0,
    output_dt: float = 1e-3,
    initial_q=None,
    initial_qd=None,
    substeps: int = 4,
    true_model: RobotModel | None = None,
    scenario: dict | None = None,
    sensor=None,
    max_wall_s: float = float("inf"),
) -> Result:
    """Simulate the sampled-data closed loop (zero-order hold at ``rate_hz``).

    The output grid is every ``round(output_dt * rate_hz)``-th sample; ``tau`` in the result is
    the torque held from each output time to the next sample, after the plant's torque limit
    (``plant.saturate``) where it has one.

    Parameters
    ----------
    sensor : Sensor, optional
        Measurement model (:class:`adaptarm.plants.faults.Sensor`); default the true state.
        It is reset at the start, so a run is repeatable. The measurements the controller saw
        are in ``result.extra["q_measured"]`` and ``["qd_measured"]``.
    max_wall_s : float
        Budget of wall time, s (``simulation.max_wall_s``), checked every 1000 samples.

    Raises
    ------
    SimulationError
        If the plant integration fails, the state becomes non-finite or the wall-time budget
        is spent.
    """
    from .._version import __version__

    n = plant.dof
    n_samples, every, h = sample_plan(duration, rate_hz, output_dt)
    ref0 = trajectory(0.0)
    q = ref0.q_d.copy() if initial_q is None else np.array(initial_q, float)
    qd = np.zeros(n) if initial_qd is None else np.array(initial_qd, float)
    x = controller.initial_state()
    plant_bps = tuple(plant.breakpoints)

    n_out = n_samples // every + 1
    T = np.empty(n_out)
    Y = np.empty((n_out, 2 * n + controller.n_states))
    TAU = np.empty((n_out, n))
    QM = np.empty((n_out, 2 * n)) if sensor is not None else None
    nfev = 0
    y = np.concatenate((q, qd))
    j = 0
    if sensor is not None:
        sensor.reset()
    saturate = plant.saturate
    t_k = 0.0
    clock = WallClock(max_wall_s, duration)
    hook = progress.current()
    if hook is not None:
        hook.start(float(duration))
    try:
        with np.errstate(all="ignore"):
            for k in range(n_samples + 1):
                t_k = k * h
                q, qd = y[:n], y[n:]
                if sensor is not None:
                    q, qd = sensor.measure(q, qd)
                ref = trajectory(t_k)
                tau, dx = controller.evaluate(t_k, q, qd, ref, x)
                if k % every == 0:
                    T[j] = t_k
                    Y[j, : 2 * n] = y
                    Y[j, 2 * n :] = x
                    TAU[j] = saturate(tau)
                    if QM is not None:
                        QM[j, :n] = q
                        QM[j, n:] = qd
                    j += 1
                    if hook is not None:
                        hook.update(t_k)
                if k == n_samples:
                    break
                if k % 1000 == 999:
                    clock.check(t_k)
                x = discrete_update(controller, x, dx, h)

                edges = [t_k, *[b for b in plant_bps if t_k < b < t_k + h], t_k + h]
                for a, b in zip(edges[:-1], edges[1:], strict=True):
                    # plant.piece: a step of the plant at an edge takes the value inside [a, b]
                    y = rk4_hold(plant.piece(a, b), a, b, y, tau, substeps)
                    nfev += 4 * substeps
                if not (all_finite_jit(y) and all_finite_jit(x)):
                    raise SimulationError(
                        "the closed loop diverged: the state became non-finite "
                        f"at t = {t_k + h:g} s"
                    )
    except (ValueError, FloatingPointError, OverflowError, np.linalg.LinAlgError) as exc:
        # a diverging state reaches the model's math (cos of inf, a singular D): say so
        raise SimulationError(
            f"the closed loop diverged at t = {t_k:g} s ({type(exc).__name__}: {exc})"
        ) from None
    solver = {
        "mode": "sampled",
        "engine": "python",
        "rate_hz": rate_hz,
        "method": "RK4",
        "substeps": substeps,
        "nfev": nfev,
        "success": True,
        "message": "integration successful",
    }
    if sensor is not None:
        solver["sensor"] = sensor.describe()
    return assemble_result(
        T[:j],
        Y[:j],
        plant,
        controller,
        trajectory,
        true_model=true_model,
        scenario=scenario,
        solver=solver,
        version=__version__,
        tau=TAU[:j],
        extra=None if QM is None else {"q_measured": QM[:j, :n], "qd_measured": QM[:j, n:]},
    )
