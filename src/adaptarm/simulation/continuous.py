"""Continuous-time closed loop: plant, controller and trajectory in one right-hand side,
integrated by :func:`scipy.integrate.solve_ivp`, piecewise between breakpoints."""

from __future__ import annotations

import warnings

import numpy as np
import scipy.integrate

from ..control.base import Controller
from ..control.lyapunov import lyapunov
from ..errors import SimulationError
from ..models.base import RobotModel
from ..plants.base import Plant
from ..trajectories import Trajectory
from .result import Result, build_result


def output_grid(duration: float, output_dt: float) -> np.ndarray:
    """0, dt, 2 dt, ..., duration (the end included even where dt does not divide it)."""
    n = int(np.floor(duration / output_dt + 1e-9))
    t = np.arange(n + 1) * output_dt
    if duration - t[-1] > 1e-9 * max(1.0, duration):
        t = np.append(t, duration)
    return t


def segments(duration: float, *breakpoint_sets) -> list[tuple[float, float]]:
    """Split [0, duration] at every breakpoint strictly inside it."""
    cuts = sorted({float(b) for bs in breakpoint_sets for b in bs if 0.0 < b < duration})
    edges = [0.0, *cuts, float(duration)]
    return list(zip(edges[:-1], edges[1:]))


class _Budget:
    """Counts right-hand-side evaluations across segments and stops a runaway integration."""

    def __init__(self, limit: float):
        self.limit = limit
        self.count = 0

    def spend(self, t: float) -> None:
        self.count += 1
        if self.count > self.limit:
            raise SimulationError(
                f"over {self.limit:.3g} right-hand-side evaluations by t = {t:.6g} s: the closed "
                "loop is too stiff or diverging (lower the gains, loosen rtol, or raise "
                "simulation.max_evaluations)"
            )


def closed_loop_rhs(plant: Plant, controller: Controller, trajectory: Trajectory, budget=None):
    """The closed-loop vector field f(t, y), y = [q, q', x_controller].

    A non-finite state (a solver's rejected trial step far off) gives a NaN derivative, which
    makes the integrator shrink its step, instead of reaching the model's math.
    """
    n = plant.dof
    nan = np.full(2 * n + controller.n_states, np.nan)

    def rhs(t, y):
        if budget is not None:
            budget.spend(t)
        if not np.isfinite(y).all():
            return nan
        q = y[:n]
        qd = y[n : 2 * n]
        x = y[2 * n :]
        ref = trajectory(t)
        tau, dx = controller.evaluate(t, q, qd, ref, x)
        qdd = plant.acceleration(t, q, qd, tau)
        return np.concatenate((qd, qdd, dx))

    return rhs


def simulate_continuous(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    *,
    duration: float,
    output_dt: float = 1e-3,
    initial_q=None,
    initial_qd=None,
    method: str = "DOP853",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    true_model: RobotModel | None = None,
    scenario: dict | None = None,
    max_evaluations: float = 5e6,
    **solver_options,
) -> Result:
    """Simulate the continuous-time closed loop and return a :class:`Result`.

    Parameters
    ----------
    plant, controller, trajectory
        The true physics, the control law and the desired motion (same number of joints).
    duration : float
        Horizon T, s.
    output_dt : float
        Spacing of the output grid, s.
    initial_q, initial_qd : array_like, optional
        Initial state; default the trajectory's start, at rest.
    method, rtol, atol, **solver_options
        Passed to :func:`scipy.integrate.solve_ivp` (``t_eval`` is the output grid).
    true_model : RobotModel, optional
        The plant's true model, for V of Eq. (A1) (default ``plant.model`` where it exists).
    scenario : dict, optional
        Stored in the result.
    max_evaluations : float
        Budget of right-hand-side evaluations over the whole run.

    Raises
    ------
    SimulationError
        If the integrator fails on any segment, the state diverges, or the budget is spent
        (the message says why and when).
    """
    from .._version import __version__

    n = plant.dof
    if controller.dof != n or trajectory.dof != n:
        raise SimulationError(
            f"joint counts differ: plant {n}, controller {controller.dof}, trajectory {trajectory.dof}"
        )
    ref0 = trajectory(0.0)
    q0 = ref0.q_d.copy() if initial_q is None else np.asarray(initial_q, float)
    qd0 = np.zeros(n) if initial_qd is None else np.asarray(initial_qd, float)
    y0 = np.concatenate((q0, qd0, controller.initial_state()))
    t_out = output_grid(duration, output_dt)

    budget = _Budget(max_evaluations)
    ts, ys = [], []
    stats = {"method": method, "rtol": rtol, "atol": atol, "nfev": 0, "njev": 0, "nlu": 0}
    y = y0
    segs = segments(duration, trajectory.breakpoints, plant.breakpoints)
    for k, (a, b) in enumerate(segs):
        last = k == len(segs) - 1
        mask = (t_out >= a) & ((t_out <= b) if last else (t_out < b))
        t_eval = t_out[mask]
        keep = t_eval.size
        if not last or t_eval.size == 0 or t_eval[-1] < b:
            t_eval = np.append(t_eval, b)
        # a step of the plant at a segment edge: the value inside [a, b] holds on it
        rhs = closed_loop_rhs(plant.piece(a, b), controller, trajectory, budget)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            # overflow in rejected trial steps is expected; failure is reported below
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = scipy.integrate.solve_ivp(
                rhs, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=t_eval,
                **solver_options,
            )
        if not sol.success:
            where = f" near t = {sol.t[-1]:.6g} s" if sol.t.size else ""
            raise SimulationError(
                f"integration failed on [{a:g}, {b:g}] s{where}: {sol.message} (the closed loop "
                "diverged or is too stiff for these gains and tolerances)"
            )
        if not np.all(np.isfinite(sol.y)):
            raise SimulationError(f"integration produced non-finite values on [{a:g}, {b:g}] s")
        for key in ("nfev", "njev", "nlu"):
            stats[key] += int(getattr(sol, key, 0) or 0)
        ts.append(sol.t[:keep])
        ys.append(sol.y[:, :keep].T)
        y = sol.y[:, -1]  # the state is continuous across breakpoints
    stats["success"] = True
    stats["message"] = "integration successful"
    t = np.concatenate(ts)
    Y = np.vstack(ys)
    return assemble_result(
        t, Y, plant, controller, trajectory, true_model=true_model, scenario=scenario,
        solver=stats, version=__version__,
    )


def assemble_result(
    t, Y, plant, controller, trajectory, *, true_model=None, scenario=None, solver=None,
    version="", tau=None, extra=None,
) -> Result:
    """Recompute every signal on the output grid from the states ``Y`` (N, 2n + n_states) and
    build the Result (:func:`adaptarm.simulation.result.build_result`).

    ``tau`` may be given (sampled-data runs hold it between samples); otherwise the controller's
    output is re-evaluated at each output time. e and r come from the filter kernel, V from the
    kernel of Eq. (A1), as in the compiled loop.
    """
    n = plant.dof
    N = t.size
    q = Y[:, :n]
    qd = Y[:, n : 2 * n]
    X = Y[:, 2 * n :]
    ref = trajectory.sample(t)
    e = np.empty((N, n))
    r = np.empty((N, n))
    tau_out = np.empty((N, n)) if tau is None else np.asarray(tau, float)
    for k in range(N):
        rk = type(ref)(ref.q_d[k], ref.qd_d[k], ref.qdd_d[k])
        sig = controller.signals(q[k], qd[k], rk, X[k])
        e[k] = sig.e
        r[k] = sig.r
        if tau is None:
            tau_out[k] = controller.output(t[k], q[k], qd[k], rk, X[k])
    if tau is None:
        tau_out = plant.saturate(tau_out)
    model = true_model if true_model is not None else getattr(plant, "model", None)
    if model is not None:
        V = lyapunov(model, controller, plant.input_scaling, q, r, X[:, controller.slice_z],
                     X[:, controller.slice_P_hat])
    else:
        V = np.full(N, np.nan)
    return build_result(
        t=t, q=q, qd=qd, X=X, ref=ref, e=e, r=r, tau=tau_out, V=V, plant=plant,
        controller=controller, true_model=true_model, scenario=scenario, solver=solver,
        version=version, extra=extra,
    )
