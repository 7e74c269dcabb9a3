"""Continuous-time closed loop: plant, controller and trajectory in one right-hand side,
integrated by :func:`scipy.integrate.solve_ivp`, piecewise between breakpoints."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from ..control.base import Controller
from ..control.lyapunov import lyapunov
from ..errors import SimulationError
from ..models.base import RobotModel
from ..plants.base import Plant
from ..trajectories import Trajectory
from . import progress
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
    return list(zip(edges[:-1], edges[1:], strict=True))


#: a stall: this many right-hand-side evaluations that move time by less than
#: STALL_TOLERANCE * max(1, |t|) (about 400 DOP853 steps of under 1e-14 s each)
STALL_WINDOW = 5000
STALL_TOLERANCE = 1e-12
#: wall time after which the pace so far is projected to the end of the run
PROJECT_AFTER_S = 5.0


class WallClock:
    """The wall-time budget of a run (``simulation.max_wall_s``), shared by the engines.

    :meth:`check` raises when the budget is spent, or (after :data:`PROJECT_AFTER_S`) when the
    pace so far projects the run to more than twice the budget.
    """

    def __init__(self, max_wall_s: float = math.inf, duration: float | None = None):
        self.max_wall_s = float(max_wall_s)
        self.duration = duration
        self.start = time.monotonic()

    def check(self, t: float) -> None:
        """Raise :class:`SimulationError` if the run at simulated time ``t`` is over budget."""
        elapsed = time.monotonic() - self.start
        if elapsed > self.max_wall_s:
            raise SimulationError(
                f"over simulation.max_wall_s = {self.max_wall_s:g} s of wall time "
                f"at t = {t:.6g} s: "
                "the closed loop is too stiff or too long to finish (gains, filter or rates too "
                "large, or the duration too long); raise simulation.max_wall_s to wait longer"
            )
        if elapsed > PROJECT_AFTER_S and self.duration:
            projected = elapsed * self.duration / t if t > 0 else math.inf
            if projected > 2.0 * self.max_wall_s:
                raise SimulationError(
                    f"at the pace so far (t = {t:.6g} s of {self.duration:g} s in {elapsed:.3g} s "
                    f"of wall time) the run would take about {projected:.3g} s, over "
                    f"simulation.max_wall_s = {self.max_wall_s:g} s: gains, filter or rates too "
                    "large, or the duration too long"
                )


class _Budget:
    """Counts right-hand-side evaluations across segments and stops a runaway integration:
    past ``limit`` evaluations, a stalled solver (time no longer advancing), or past the
    wall-time budget."""

    def __init__(self, limit: float, clock: WallClock | None = None):
        self.limit = limit
        self.count = 0
        self.clock = clock
        self.t_max = -math.inf
        self.t_low = math.inf  # the lowest time of this window's evaluations
        self.t_mark: float | None = None

    def spend(self, t: float) -> None:
        self.count += 1
        if t > self.t_max:
            self.t_max = t
        if t < self.t_low:
            self.t_low = t
        if self.count > self.limit:
            raise SimulationError(
                f"over {self.limit:.3g} right-hand-side evaluations by t = {t:.6g} s: the closed "
                "loop is too stiff or diverging (lower the gains, loosen rtol, or raise "
                "simulation.max_evaluations)"
            )
        if self.count % 500 == 0 and self.clock is not None:
            self.clock.check(self.t_max)
            self._project()
        if self.count % STALL_WINDOW == 0:
            # the lowest evaluation time of a window is about the step accepted at its start
            # (trial stages lie ahead of it): compare one window's with the previous one's
            if self.t_mark is not None:
                moved = self.t_low - self.t_mark
                if moved < STALL_TOLERANCE * max(1.0, abs(self.t_low)):
                    raise SimulationError(
                        f"the solver stalled at t = {self.t_low:.3g} s ({STALL_WINDOW} "
                        f"right-hand-side evaluations moved time by {moved:.2g} s): the closed "
                        "loop is too stiff to integrate; the gains (controller.K, Ki, gamma), "
                        "the filter (lambda) or the trajectory's rates are likely too large"
                    )
            self.t_mark = self.t_low
            self.t_low = math.inf

    def _project(self) -> None:
        """After PROJECT_AFTER_S of wall time: stop a run whose pace so far needs more than
        twice the evaluation budget (rather than spending all of it first)."""
        clock = self.clock
        assert clock is not None  # called only with a clock (__call__)
        if not clock.duration or time.monotonic() - clock.start <= PROJECT_AFTER_S:
            return
        needed = self.count * clock.duration / self.t_max if self.t_max > 0 else math.inf
        if needed > 2.0 * self.limit:
            raise SimulationError(
                f"at the pace so far (t = {self.t_max:.6g} s of {clock.duration:g} s in "
                f"{self.count} right-hand-side evaluations) the run needs about {needed:.3g}, over "
                f"simulation.max_evaluations = {self.limit:.3g}: gains, filter or rates too large, "
                "or the duration too long"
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
    max_wall_s: float = math.inf,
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
    method, rtol, atol
        Passed to :func:`scipy.integrate.solve_ivp` (``t_eval`` is the output grid).
    true_model : RobotModel, optional
        The plant's true model, for V of Eq. (A1) (default ``plant.model`` where it exists).
    scenario : dict, optional
        Stored in the result.
    max_evaluations : float
        Budget of right-hand-side evaluations over the whole run.
    max_wall_s : float
        Budget of wall time, s (``simulation.max_wall_s``).
    **solver_options
        Further options of :func:`scipy.integrate.solve_ivp`.

    Raises
    ------
    SimulationError
        If the integrator fails on any segment, the state diverges, the solver stalls (time no
        longer advancing), or a budget is spent (the message says why and when).
    """
    import scipy.integrate  # here, not at import: slow to import, the sampled engines never need it

    from .._version import __version__

    n = plant.dof
    if controller.dof != n or trajectory.dof != n:
        raise SimulationError(
            f"joint counts differ: plant {n}, controller {controller.dof}, trajectory "
            f"{trajectory.dof}"
        )
    ref0 = trajectory(0.0)
    q0 = ref0.q_d.copy() if initial_q is None else np.asarray(initial_q, float)
    qd0 = np.zeros(n) if initial_qd is None else np.asarray(initial_qd, float)
    y0 = np.concatenate((q0, qd0, controller.initial_state()))
    t_out = output_grid(duration, output_dt)

    if getattr(controller, "sampled_only", False):  # a law with sample-time events
        raise SimulationError(
            f"law {controller.law!r} updates its state at the samples: it "
            "needs the sampled-data loop (simulation.mode = 'sampled')"
        )
    budget = _Budget(max_evaluations, WallClock(max_wall_s, duration))
    ts, ys = [], []
    stats: dict[str, Any] = {
        "method": method,
        "rtol": rtol,
        "atol": atol,
        "nfev": 0,
        "njev": 0,
        "nlu": 0,
    }
    y = y0
    segs = segments(duration, trajectory.breakpoints, plant.breakpoints)
    hook = progress.current()
    if hook is not None:
        hook.start(float(duration))
    for k, (a, b) in enumerate(segs):
        last = k == len(segs) - 1
        mask = (t_out >= a) & ((t_out <= b) if last else (t_out < b))
        t_eval = t_out[mask]
        keep = t_eval.size
        if not last or t_eval.size == 0 or t_eval[-1] < b:
            t_eval = np.append(t_eval, b)
        # a step of the plant at a segment edge: the value inside [a, b] holds on it
        rhs = closed_loop_rhs(plant.piece(a, b), controller, trajectory, budget)
        if hook is not None:
            rhs = progress.tracking(rhs, hook)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            # overflow in rejected trial steps is expected; failure is reported below
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                sol = scipy.integrate.solve_ivp(
                    rhs,
                    (a, b),
                    y,
                    method=method,
                    rtol=rtol,
                    atol=atol,
                    t_eval=t_eval,
                    **solver_options,
                )
            except (
                FloatingPointError,
                OverflowError,
                ZeroDivisionError,
                np.linalg.LinAlgError,
            ) as exc:
                # a diverging state reaching the model's math (a singular D, an overflow)
                raise SimulationError(
                    f"the closed loop diverged near t = {budget.t_max:.6g} s "
                    f"({type(exc).__name__}: {' '.join(str(exc).split())})"
                ) from None
        if not sol.success:
            # sol.t is a list, not an array, when the solver fails before its first output
            reached = np.asarray(sol.t, dtype=float).reshape(-1)
            t_fail = reached[-1] if reached.size else budget.t_max
            where = f" near t = {t_fail:.6g} s" if math.isfinite(t_fail) else ""
            raise SimulationError(
                f"integration failed on [{a:g}, {b:g}] s{where}: "
                f"{' '.join(str(sol.message).split())} (the closed loop "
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
        t,
        Y,
        plant,
        controller,
        trajectory,
        true_model=true_model,
        scenario=scenario,
        solver=stats,
        version=__version__,
    )


def assemble_result(
    t,
    Y,
    plant,
    controller,
    trajectory,
    *,
    true_model=None,
    scenario=None,
    solver=None,
    version="",
    tau=None,
    extra=None,
) -> Result:
    """Recompute every signal on the output grid from the states ``Y`` (N, 2n + n_states) and
    build the Result (:func:`adaptarm.simulation.result.build_result`).

    ``tau`` may be given (sampled-data runs hold it between samples); otherwise the controller's
    output is re-evaluated at each output time
    (:meth:`adaptarm.control.base.Controller.trace`). e and r come from
    the filter kernel, V from the kernel of Eq. (A1), as in the compiled loop.
    """
    n = plant.dof
    N = t.size
    q = Y[:, :n]
    qd = Y[:, n : 2 * n]
    X = Y[:, 2 * n :]
    ref = trajectory.sample(t)
    e, r, tau_out = controller.trace(t, q, qd, ref, X, output=tau is None)
    tau_out = plant.saturate(tau_out) if tau is None else np.asarray(tau, float)
    model = true_model if true_model is not None else getattr(plant, "model", None)
    if model is not None:
        V = lyapunov(
            model,
            controller,
            plant.input_scaling,
            q,
            r,
            X[:, controller.slice_z],
            X[:, controller.slice_P_hat],
        )
        payload = getattr(plant, "payload", None)
        after = np.zeros(N, bool) if payload is None else t >= payload.at
        if after.any():  # with the payload attached: D and P of the model that carries it
            from ..models.payload import with_payload

            V[after] = lyapunov(
                with_payload(model, payload),
                controller,
                plant.input_scaling,
                q[after],
                r[after],
                X[after][:, controller.slice_z],
                X[after][:, controller.slice_P_hat],
            )
    else:
        V = np.full(N, np.nan)
    return build_result(
        t=t,
        q=q,
        qd=qd,
        X=X,
        ref=ref,
        e=e,
        r=r,
        tau=tau_out,
        V=V,
        plant=plant,
        controller=controller,
        true_model=true_model,
        scenario=scenario,
        solver=solver,
        version=version,
        extra=extra,
    )
