r"""A controller object for your own control loop (a real robot at 1 kHz, or another simulator).

:class:`Controller` wraps one of adaptarm's control laws (by default the paper's adaptive law,
Eqs. 17, 18, 23, optionally with a robust modification and anti-windup) and a desired
trajectory. Each call ``tau = ctrl.step(t, q, qd)``

1. checks the measurement (guard): a wrong-length or non-finite q or qd, or a time earlier than
   the last step, raises :class:`MeasurementError` and leaves the controller untouched;
2. advances the controller's own state over the time since its last step by forward Euler,
   x(t_k) = x(t_{k-1}) + (t_k - t_{k-1}) f(t_{k-1}, ...), then applies the law's
   ``post_update`` hook (robust projection); the first step only initialises;
3. evaluates tau = A_hat^-1 [Psi P_hat + K r + Ki z] (Eq. 17/18) and the state derivative f at
   the new measurement, clips tau to ``torque_limit`` if one is set, and returns it.

This is exactly the discrete-time controller of the sampled-data engine
(:func:`adaptarm.simulation.sampled.simulate_sampled`), so a loop driving a simulator with it
reproduces that engine. A non-finite torque is never returned: if tau or the state derivative
is non-finite, :class:`ControllerFault` is raised and the state is left as it was.

Its state (:class:`ControllerState`: the time of the last step, x = [z, P_hat, x_f] and the
pending derivative) can be read with :meth:`Controller.state` and put back with
:meth:`Controller.restore`, so a loop can checkpoint and resume exactly.

Examples
--------
>>> ctrl = Controller.from_scenario("scenario.toml")
>>> ctrl.reset()
>>> while running:
...     tau = ctrl.step(t, q, qd)       # then send tau to the drives
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .control.adaptive import AdaptiveController
from .control.base import Controller as ControlLaw
from .control.base import Reference
from .control.kernels import euler_update_jit, flatten_law
from .errors import AdaptarmError
from .models.base import RobotModel


class MeasurementError(AdaptarmError, ValueError):
    """A measurement passed to :meth:`Controller.step` is unusable (the state is untouched)."""


class ControllerFault(AdaptarmError, ArithmeticError):
    """The law produced a non-finite torque or state derivative (the state is untouched)."""


@dataclass(frozen=True)
class ControllerState:
    """A checkpoint of a :class:`Controller`.

    Attributes
    ----------
    t : float or None
        Time of the last step, s (None before the first step).
    x : ndarray
        Controller state [z, P_hat, x_f] at that step.
    dx : ndarray
        Its derivative at that step, applied over the interval to the next step.
    """

    t: float | None
    x: np.ndarray
    dx: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (JSON-serialisable)."""
        return {"t": self.t, "x": self.x.tolist(), "dx": self.dx.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ControllerState":
        return cls(None if d["t"] is None else float(d["t"]), np.array(d["x"], float), np.array(d["dx"], float))


class Controller:
    """The paper's adaptive controller as an object for a real-time loop.

    Parameters
    ----------
    model : RobotModel
        The controller's model (gives the regressor Psi; its true parameters are not used).
    trajectory : Trajectory or callable
        ``trajectory(t)`` returns the Reference (q_d, q_d', q_d'') at time t.
    A_hat, K, Ki, Gamma, P_hat0, filter, adapt, robust, anti_windup
        As for :class:`adaptarm.control.AdaptiveController` (Eqs. 17, 18, 23).
    torque_limit : array_like, shape (n,), optional
        The returned tau is clipped to +-torque_limit (and anti-windup acts on it).

    See :meth:`from_scenario` and :meth:`from_law` for the other ways to make one.
    """

    def __init__(
        self, model: RobotModel, trajectory: Callable[[float], Reference], *, A_hat=1.0, K,
        Ki=0.0, Gamma=1.0, P_hat0=None, filter=None, adapt=True, robust=None, torque_limit=None,
        anti_windup="none",
    ):
        law = AdaptiveController(
            model, A_hat=A_hat, K=K, Ki=Ki, Gamma=Gamma, P_hat0=P_hat0, filter=filter,
            adapt=adapt, robust=robust, torque_limit=torque_limit, anti_windup=anti_windup,
        )
        self._setup(law, trajectory, torque_limit)

    @classmethod
    def from_law(cls, law: ControlLaw, trajectory, *, torque_limit=None) -> "Controller":
        """Wrap an already built control law (adaptive, non-adaptive, computed torque)."""
        self = cls.__new__(cls)
        self._setup(law, trajectory, torque_limit)
        return self

    @classmethod
    def from_scenario(cls, scenario) -> "Controller":
        """From a scenario (TOML path, dict or Scenario): its ``[controller]`` and
        ``[trajectory]`` sections and ``plant.torque_limit`` (the other plant keys describe the
        robot, not the controller, and are ignored)."""
        from .scenario import build_controller, build_trajectory, load_scenario

        scn = load_scenario(scenario)
        limit = scn["plant"].get("torque_limit")
        law = build_controller(scn["controller"], scn.model(), torque_limit=limit)
        return cls.from_law(law, build_trajectory(scn["trajectory"]), torque_limit=limit)

    def _setup(self, law: ControlLaw, trajectory, torque_limit) -> None:
        from .control.gains import positive_vector

        self.law = law
        self.model = law.model
        self.dof = n = law.dof
        if getattr(trajectory, "dof", n) != n:
            raise AdaptarmError(f"trajectory has {trajectory.dof} joints, the controller {n}")
        self.trajectory = trajectory
        self.torque_limit = None if torque_limit is None else positive_vector("torque_limit", torque_limit, n)
        self._neg_limit = None if self.torque_limit is None else -self.torque_limit
        m = law.n_states
        # preallocated buffers: measurement scratch, committed state, candidate state
        self._q = np.empty(n)
        self._qd = np.empty(n)
        self._x = np.empty(m)
        self._x_new = np.empty(m)
        self._dx = np.empty(m)
        self._dx_new = np.empty(m)
        self._fast = self._compiled_step()
        self.reset()

    def _compiled_step(self):
        """The compiled guarded step (``realtime_step`` of the compiled loop) where
        :func:`adaptarm.simulation.capability.supports` finds that the law's kernels reproduce
        it. Returns a callable ``(t, q, qd) -> tau`` bound to preallocated buffers, or None
        where it does not apply."""
        from .simulation.capability import supports

        law = self.law
        if supports(None, law) is not None:
            return None
        try:
            from .compiled import kernels_for, loop_module

            ks = kernels_for(law.model)
            kernel = loop_module(ks).realtime_step
        except (ImportError, AdaptarmError):
            return None
        n, p = law.dof, law.n_parameters
        ints, F = flatten_law(law.arrays())
        geom = np.ascontiguousarray(ks.geometry(law.model), dtype=float)
        limit = np.zeros(0) if self.torque_limit is None else self.torque_limit
        work = (np.empty((6, n)), np.empty((n, p)))
        tau = np.empty(n)
        traj = self.trajectory
        asc = np.ascontiguousarray
        consts = (n, p, geom, ints, F, limit, *work, tau)

        def fast(t, q, qd):
            ref = traj(t)
            dt = -1.0 if self._t is None else t - self._t
            code = kernel(q, qd, asc(ref.q_d, dtype=float), asc(ref.qd_d, dtype=float),
                          asc(ref.qdd_d, dtype=float), dt, self._x, self._dx, self._x_new,
                          self._dx_new, *consts)
            if code == 1:
                raise MeasurementError("measurement t, q or qd contains NaN or inf")
            if code == 2:
                raise ControllerFault(
                    f"control law gave a non-finite torque or state derivative at t = {t} s"
                )
            self._x_new, self._x = self._x, self._x_new
            self._dx_new, self._dx = self._dx, self._dx_new
            self._t = t
            return tau.copy()

        return fast

    # -------------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to the initial state x(0) = [0, P_hat(0), 0]; the next step initialises."""
        self._x[:] = self.law.initial_state()
        self._dx[:] = 0.0
        self._t = None

    def state(self) -> ControllerState:
        """A copy of the current state (a checkpoint)."""
        return ControllerState(self._t, self._x.copy(), self._dx.copy())

    def restore(self, state: ControllerState) -> None:
        """Resume from a checkpoint made by :meth:`state` (of a controller of the same shape)."""
        x = np.asarray(state.x, float)
        dx = np.asarray(state.dx, float)
        if x.shape != self._x.shape or dx.shape != self._dx.shape:
            raise AdaptarmError(f"state has {x.size} entries, this controller {self._x.size}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(dx))):
            raise AdaptarmError("state to restore is not finite")
        self._x[:] = x
        self._dx[:] = dx
        self._t = None if state.t is None else float(state.t)

    @property
    def t(self) -> float | None:
        """Time of the last step."""
        return self._t

    @property
    def P_hat(self) -> np.ndarray:
        """Current parameter estimate (a copy)."""
        return self._x[self.law.slice_P_hat].copy()

    @property
    def z(self) -> np.ndarray:
        """Current integral of r (a copy)."""
        return self._x[self.law.slice_z].copy()

    def ratio_estimate(self) -> np.ndarray:
        """Drift monitor: the current estimate of a_i / a_1 from the shared copies in P_hat
        (Eq. 24; :func:`adaptarm.analysis.drift.ratio_estimate`)."""
        from .analysis.drift import ratio_estimate

        return ratio_estimate(self._x[self.law.slice_P_hat], self.model, self.law.A_hat)

    def drifted(self, tolerance: float, expected_ratio=None) -> np.ndarray:
        """Drift monitor flags: True for a joint whose estimated a_i / a_1 differs from
        ``expected_ratio`` (default the controller's belief ahat_i / ahat_1) by more than
        ``tolerance`` (relative). A joint without an estimate is not flagged."""
        A_hat = self.law.A_hat
        expected = A_hat / A_hat[0] if expected_ratio is None else np.asarray(expected_ratio, float)
        with np.errstate(invalid="ignore"):
            return np.abs(self.ratio_estimate() / expected - 1.0) > tolerance

    # --------------------------------------------------------------------------------- step
    def step(self, t: float, q, qd) -> np.ndarray:
        """One control step: the torque to apply from t until the next step.

        Parameters
        ----------
        t : float
            Time of the measurement, s (not earlier than the last step).
        q, qd : array_like, shape (n,)
            Measured joint positions (rad) and velocities (rad/s).

        Returns
        -------
        tau : ndarray, shape (n,)
            Finite commanded torque, N m (clipped to ``torque_limit`` where set).

        Raises
        ------
        MeasurementError
            Wrong length or non-finite q, qd or t, or t before the last step; nothing changes.
        ControllerFault
            The law produced a non-finite value; nothing changes.
        """
        n = self.dof
        try:
            t = float(t)
            if len(q) != n or len(qd) != n:
                raise MeasurementError(
                    f"q and qd must have {n} entries each, got {len(q)} and {len(qd)}"
                )
            self._q[:] = q
            self._qd[:] = qd
        except MeasurementError:
            raise
        except (TypeError, ValueError) as exc:
            raise MeasurementError(f"measurement must be a number t and two sequences of {n} numbers ({exc})") from None
        if self._fast is None and not (
            math.isfinite(t) and np.isfinite(self._q).all() and np.isfinite(self._qd).all()
        ):
            raise MeasurementError("measurement t, q or qd contains NaN or inf")
        if self._t is not None and t < self._t:
            raise MeasurementError(f"t = {t} s is earlier than the last step ({self._t} s)")
        if self._fast is not None:  # one compiled call: guard, Euler, Eqs. (17), (18), (23)
            if not math.isfinite(t):
                raise MeasurementError("measurement t, q or qd contains NaN or inf")
            return self._fast(t, self._q, self._qd)
        return self._core(t, self._q, self._qd)

    def _core(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The numeric step on checked inputs: Euler update, projection, law, clip, commit.

        Writes the candidate state into a scratch buffer and commits it only when the torque
        and the derivative are finite. This is the one place a compiled kernel would replace.
        """
        x = self._x_new
        if self._t is None:
            x[:] = self._x
        else:
            euler_update_jit(self._x, self._dx, t - self._t, x)
            self.law.post_update(x)
        tau, dx = self.law.evaluate(t, q, qd, self.trajectory(t), x)
        if self.torque_limit is not None:
            tau = np.minimum(np.maximum(tau, self._neg_limit), self.torque_limit)
        if not (np.isfinite(tau).all() and np.isfinite(dx).all()):
            raise ControllerFault(f"control law gave a non-finite torque or state derivative at t = {t} s")
        self._x_new, self._x = self._x, x
        self._dx[:] = dx
        self._t = t
        return tau


__all__ = ["Controller", "ControllerState", "MeasurementError", "ControllerFault"]
