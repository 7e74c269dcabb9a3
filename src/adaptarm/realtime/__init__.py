r"""A controller object for your own control loop (a real robot at 1 kHz, or another simulator).

:class:`Controller` wraps one of adaptarm's control laws (by default the paper's adaptive law,
Eqs. 17, 18, 23, optionally with a robust modification and anti-windup) and a desired
trajectory. Each call ``tau = ctrl.step(t, q, qd)``

1. checks the measurement (guard), and on any failure raises :class:`MeasurementError` and
   leaves the controller untouched:

   - t, q and qd must be real numbers (Python float or int, NumPy real scalars; q and qd
     NumPy real arrays or lists/tuples of real numbers, shape (n,)): strings, booleans,
     complex numbers and object arrays are refused, not converted;
   - every entry must be finite and plausible: within ``q_bounds`` and ``qd_limit``, by default
     the joint limits of a URDF model where the URDF gives them, and in any case within
     +-:data:`MEASUREMENT_LIMIT` (1e6 rad, m, rad/s or m/s: a larger reading is a corrupted
     value, not a robot);
   - t must be later than the last step and at most ``max_dt`` after it (default
     :data:`MAX_DT_PERIODS` = 5 sample periods of the loop's ``rate_hz``): a clock glitch or a
     pause is not integrated over. After a pause, :meth:`Controller.resume` re-anchors the
     clock explicitly;
2. advances the controller's own state over the time since its last step by forward Euler,
   x(t_k) = x(t_{k-1}) + (t_k - t_{k-1}) f(t_{k-1}, ...), then applies the law's
   ``post_update`` hook (robust projection); the first step only initialises;
3. evaluates tau = A_hat^-1 [Psi P_hat + K r + Ki z] (Eq. 17/18) and the state derivative f at
   the new measurement, clips tau to ``torque_limit`` if one is set, and returns it.

This is exactly the discrete-time controller of the sampled-data engine
(:func:`adaptarm.simulation.sampled.simulate_sampled`), so a loop driving a simulator with it
reproduces that engine. A non-finite torque is never returned: if tau, the state derivative
or the new state is non-finite, :class:`ControllerFault` is raised and the state is left as it
was.

Its state (:class:`ControllerState`: the time of the last step, x = [z, P_hat, x_f], the
pending derivative and the fingerprint of the controller) can be read with
:meth:`Controller.state` and put back with :meth:`Controller.restore`, which refuses a
checkpoint of another controller (other gains, filter, law options, model or clock) and any
malformed field, so a loop can checkpoint and resume exactly.

Examples
--------
>>> ctrl = Controller.from_scenario("scenario.toml")
>>> ctrl.reset()
>>> while running:
...     tau = ctrl.step(t, q, qd)       # then send tau to the drives
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
from numba.experimental import structref

from ..control.adaptive import AdaptiveController
from ..control.base import Controller as ControlLaw
from ..control.base import Reference, scenario_names
from ..control.kernels import euler_update_jit
from ..errors import AdaptarmError, ModelError
from ..models.base import RobotModel

#: default ``max_dt``: this many sample periods (1 / ``rate_hz``)
MAX_DT_PERIODS = 5
#: the loop rate assumed when none is given (Hz), also the scenario default
DEFAULT_RATE_HZ = 1000.0
#: no entry of q or qd may exceed this magnitude (rad, m, rad/s, m/s), whatever the bounds
MEASUREMENT_LIMIT = 1e6

_F64 = np.dtype(np.float64)


@structref.register
class _StepBuffersType(numba.types.StructRef):
    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, numba.types.unliteral(typ)) for name, typ in fields)


class StepBuffers(structref.StructRefProxy):
    """Everything the compiled real-time step (``realtime_step`` of :func:`step_module`) reads
    and writes, preallocated once: the state x, dx and the candidates x_new, dx_new; tau;
    the workspace e, ed, r, qr_d, qr_dd, a (n) and Psi (n, p); the reference (3, n); the
    model's geom; the law's LawArrays ``L``; the torque limit (empty: none); the bounds
    q_lo, q_hi, qd_lim; the trajectory's ``flat_trajectory`` tuple."""


_STEP_FIELDS = (
    "x",
    "dx",
    "x_new",
    "dx_new",
    "tau",
    "e",
    "ed",
    "r",
    "qr_d",
    "qr_dd",
    "a",
    "Psi",
    "ref",
    "geom",
    "L",
    "torque_limit",
    "q_lo",
    "q_hi",
    "qd_lim",
    "traj",
)
structref.define_proxy(StepBuffers, _StepBuffersType, list(_STEP_FIELDS))


@numba.njit(cache=True)
def _new_step_buffers(  # type: ignore[no-untyped-def]
    x,
    dx,
    x_new,
    dx_new,
    tau,
    e,
    ed,
    r,
    qr_d,
    qr_dd,
    a,
    Psi,
    ref,
    geom,
    L,
    torque_limit,
    q_lo,
    q_hi,
    qd_lim,
    traj,
):  # pragma: no cover - compiled
    """A :class:`StepBuffers` (the proxy's own constructor compiles anew in each process)."""
    return StepBuffers(
        x,
        dx,
        x_new,
        dx_new,
        tau,
        e,
        ed,
        r,
        qr_d,
        qr_dd,
        a,
        Psi,
        ref,
        geom,
        L,
        torque_limit,
        q_lo,
        q_hi,
        qd_lim,
        traj,
    )


#: the same, not cached on disk: for a law of the Law interface, whose constants' type lives in
#: a generated module that a later process may not have (a stale entry in this module's cache
#: index would name it)
_new_own_step_buffers = numba.njit(_new_step_buffers.py_func)

_REAL_KINDS = "fiu"
_SCALAR_TYPES = (float, int, np.floating, np.integer)


class MeasurementError(AdaptarmError, ValueError):
    """A measurement passed to :meth:`Controller.step` is unusable (the state is untouched)."""


class ControllerFault(AdaptarmError, ArithmeticError):
    """The law produced a non-finite torque or state (the state is untouched)."""


class CheckpointError(AdaptarmError, ValueError):
    """A checkpoint given to :meth:`Controller.restore` does not fit this controller."""


def step_module(kernels: Any, law: Any = None) -> ModuleType:
    """The real-time step template (:mod:`adaptarm.realtime._step`) bound to a kernel set, with
    the controller's step bound to the same set
    (:func:`adaptarm.control.compiled.step_module`) in its ``STEP`` import (once per process).

    Parameters
    ----------
    kernels : KernelSet or str
        The law's model's kernel set (:func:`adaptarm.models.kernels.kernels_for`).
    law : Controller or type, optional
        The law (a law of the :class:`adaptarm.control.Law` interface gets a step bound to its
        slot; None: the built-in laws').

    Returns
    -------
    module
        The generated module; its ``realtime_step`` is what :meth:`Controller.step` calls.
    """
    from ..control.compiled import law_slot
    from ..control.compiled import step_module as control_step
    from ..jit.binding import bind
    from . import _step

    step = control_step(kernels, announce=False, law=law)
    return bind(
        _step,
        kernels,
        "realtime",
        extra={"STEP": step.__name__},
        tag=law_slot(law)[1],
        announce="the real-time step",
    )


def _is_real(v: object) -> bool:
    """A real scalar: Python float or int, NumPy floating or integer; never bool or complex."""
    return isinstance(v, _SCALAR_TYPES) and not isinstance(v, bool)


def _type_name(v: object) -> str:
    if isinstance(v, np.ndarray):
        return f"array of dtype {v.dtype}"
    return type(v).__name__


@dataclass(frozen=True)
class ControllerState:
    """A checkpoint of a :class:`Controller`.

    Attributes
    ----------
    t : float or None
        Time of the last step (or of :meth:`Controller.resume`), s; None before the first step.
    x : ndarray
        Controller state [z, P_hat, x_f] at that step.
    dx : ndarray
        Its derivative at that step, applied over the interval to the next step.
    fingerprint : str or None
        :attr:`Controller.fingerprint` of the controller that made the checkpoint.
    """

    t: float | None
    x: np.ndarray
    dx: np.ndarray
    fingerprint: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (JSON-serialisable)."""
        return {
            "t": self.t,
            "x": np.asarray(self.x).tolist(),
            "dx": np.asarray(self.dx).tolist(),
            "fingerprint": self.fingerprint,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ControllerState:
        """Inverse of :meth:`to_dict`; a malformed field raises :class:`CheckpointError`."""
        if not isinstance(d, Mapping):
            raise CheckpointError(f"checkpoint must be a mapping, got {type(d).__name__}")
        missing = [k for k in ("t", "x", "dx", "fingerprint") if k not in d]
        if missing:
            raise CheckpointError(f"checkpoint lacks {', '.join(missing)}")
        t = _checkpoint_time(d["t"], "null")
        arrays = []
        for key in ("x", "dx"):
            v = d[key]
            if not isinstance(v, (list, tuple)) or not all(_is_real(e) for e in v):
                raise CheckpointError(f"checkpoint {key} must be a list of real numbers")
            try:
                arrays.append(np.array(v, dtype=float))
            except OverflowError:
                raise CheckpointError(f"checkpoint {key} is out of the float range") from None
        fp = d["fingerprint"]
        if fp is not None and not isinstance(fp, str):
            raise CheckpointError(
                f"checkpoint fingerprint must be a string, got {type(fp).__name__}"
            )
        return cls(t, arrays[0], arrays[1], fp)


def _checkpoint_time(t: Any, none: str) -> float | None:
    """A checkpoint's time as a float (None stays None); CheckpointError for anything but a
    real number, or one beyond the float range (a Python int such as 10**400). ``none`` is how
    the checkpoint's format spells the missing time (JSON's ``null``, Python's ``None``)."""
    if t is None:
        return None
    if not _is_real(t):
        raise CheckpointError(f"checkpoint t must be a real number or {none}, got {_type_name(t)}")
    try:
        return float(t)
    except OverflowError:  # a Python int beyond the float range
        raise CheckpointError("checkpoint t is out of the float range") from None


def _digest(obj: object) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


class Controller:
    """The paper's adaptive controller as an object for a real-time loop.

    Parameters
    ----------
    model : RobotModel
        The controller's model (gives the regressor Psi; its true parameters are not used).
    trajectory : Trajectory or callable
        ``trajectory(t)`` returns the Reference (q_d, q_d', q_d'') at time t.
    A_hat, K, Ki, Gamma, P_hat0, filter, adapt, robust
        As for :class:`adaptarm.control.AdaptiveController` (Eqs. 17, 18, 23).
    torque_limit : array_like, shape (n,), or "none", optional
        The returned tau is clipped to +-torque_limit (and anti-windup acts on it); inf for a
        joint without a limit. Default: ``model.torque_limits`` where the model knows them (a
        URDF's ``<limit effort>``; effort 0 or missing: no limit for that joint), else none;
        ``"none"`` turns the limit off.
    anti_windup : {"none", "conditional"}
        As for :class:`adaptarm.control.AdaptiveController`.
    rate_hz : float, optional
        The loop's nominal rate, Hz (default 1000); sets the default ``max_dt``.
    max_dt : float, optional
        Longest accepted time between two steps, s (default ``MAX_DT_PERIODS / rate_hz``,
        5 ms at 1 kHz; ``math.inf`` turns the check off). A longer gap raises
        :class:`MeasurementError`; call :meth:`resume` to go on after a pause.
    q_bounds : (lower, upper), optional
        Plausible joint positions (scalars or length-n arrays; -inf/inf for none). Default:
        ``model.joint_limits`` where the model knows them (a URDF's position limits), else none.
    qd_limit : float or array_like, optional
        Plausible |qd| per joint (default none). Outside the bounds, or beyond
        +-:data:`MEASUREMENT_LIMIT` in any case, a measurement raises :class:`MeasurementError`.

    Notes
    -----
    See :meth:`from_scenario` and :meth:`from_law` for the other ways to make one.
    """

    #: the time of the last step (None before the first one)
    _t: float | None
    #: the drift monitor's (window, threshold), where a scenario's [drift_monitor] gave them
    _excitation_settings: tuple[Any, Any]

    @scenario_names
    def __init__(
        self,
        model: RobotModel,
        trajectory: Callable[[float], Reference],
        *,
        A_hat: npt.ArrayLike = 1.0,
        K: npt.ArrayLike,
        Ki: npt.ArrayLike = 0.0,
        Gamma: npt.ArrayLike = 1.0,
        P_hat0: npt.ArrayLike | None = None,
        filter: Any = None,
        adapt: bool = True,
        robust: Any = None,
        torque_limit: Any = None,
        anti_windup: str = "none",
        rate_hz: float | None = None,
        max_dt: float | None = None,
        q_bounds: Any = None,
        qd_limit: Any = None,
    ) -> None:
        limit = _torque_limit(model, torque_limit)
        torque_limit = "none" if limit is None else limit  # resolved: _setup keeps it as is
        law = AdaptiveController(
            model,
            A_hat=A_hat,
            K=K,
            Ki=Ki,
            Gamma=Gamma,
            P_hat0=P_hat0,
            filter=filter,
            adapt=adapt,
            robust=robust,
            torque_limit=limit,
            anti_windup=anti_windup,
        )
        self._setup(
            law,
            trajectory,
            torque_limit,
            rate_hz=rate_hz,
            max_dt=max_dt,
            q_bounds=q_bounds,
            qd_limit=qd_limit,
        )

    @classmethod
    def from_law(
        cls,
        law: ControlLaw,
        trajectory: Callable[[float], Reference],
        *,
        torque_limit: Any = None,
        rate_hz: float | None = None,
        max_dt: float | None = None,
        q_bounds: Any = None,
        qd_limit: Any = None,
        model: RobotModel | None = None,
        **settings: Any,
    ) -> Controller:
        """Wrap an already built control law (any of adaptarm's, or of the
        :class:`adaptarm.control.Law` interface); the keywords as for the constructor.

        ``law`` may also be a Law class: it is built on ``model`` with ``settings`` (its keys,
        and ``A_hat``, ``filter``, ``P_hat0``), e.g. ``Controller.from_law(NormalizedGradient,
        trajectory, model=model, K=20.0, gamma=4.0, nu=0.3)``."""
        if isinstance(law, type):
            if model is None:
                raise ModelError(
                    f"from_law({law.__qualname__}, ...): give the model= to build the law on"
                )
            law = law(model, **settings)
        elif model is not None or settings:
            raise ModelError(
                "from_law: model= and law settings are for a Law class, not a built law"
            )
        self = cls.__new__(cls)
        self._setup(
            law,
            trajectory,
            torque_limit,
            rate_hz=rate_hz,
            max_dt=max_dt,
            q_bounds=q_bounds,
            qd_limit=qd_limit,
        )
        return self

    @classmethod
    def from_scenario(
        cls,
        scenario: Any,
        *,
        rate_hz: float | None = None,
        max_dt: float | None = None,
        q_bounds: Any = None,
        qd_limit: Any = None,
    ) -> Controller:
        """From a scenario (TOML path, dict or Scenario): its ``[controller]`` and
        ``[trajectory]`` sections, ``plant.torque_limit`` (by default the robot's URDF
        efforts: :func:`adaptarm.scenario.torque_limit_of`) and ``simulation.rate_hz`` (the
        loop rate, default 1000 Hz, which sets the default ``max_dt``); the other plant keys
        describe the robot, not the controller, and are ignored. The keywords as for the
        constructor (``rate_hz`` overrides the scenario's)."""
        from ..scenario import build_controller, build_trajectory, load_scenario, torque_limit_of

        scn = load_scenario(scenario)
        limit = torque_limit_of(scn)
        if rate_hz is None:
            rate_hz = scn["simulation"].get("rate_hz", DEFAULT_RATE_HZ)
        from ..analysis.drift import excitation_settings

        law = build_controller(scn["controller"], scn.model(), torque_limit=limit)
        out = cls.from_law(
            law,
            build_trajectory(scn["trajectory"]),
            torque_limit="none" if limit is None else limit,
            rate_hz=rate_hz,
            max_dt=max_dt,
            q_bounds=q_bounds,
            qd_limit=qd_limit,
        )
        out._excitation_settings = excitation_settings(scn["drift_monitor"])
        return out

    def _setup(
        self,
        law: ControlLaw,
        trajectory: Callable[[float], Reference],
        torque_limit: Any,
        *,
        rate_hz: Any,
        max_dt: Any,
        q_bounds: Any,
        qd_limit: Any,
    ) -> None:
        self.law = law
        self.model = law.model
        self.dof = n = law.dof
        traj_dof = getattr(trajectory, "dof", n)
        if traj_dof != n:
            raise AdaptarmError(f"trajectory has {traj_dof} joints, the controller {n}")
        self.trajectory = trajectory
        self.torque_limit = _torque_limit(self.model, torque_limit)
        self._neg_limit = None if self.torque_limit is None else -self.torque_limit
        self._setup_guard(rate_hz, max_dt, q_bounds, qd_limit)
        m = law.n_states
        self._shape = (n,)
        # preallocated buffers: measurement scratch, committed state, candidate state
        self._q = np.empty(n)
        self._qd = np.empty(n)
        self._x = np.empty(m)
        self._x_new = np.empty(m)
        self._dx = np.empty(m)
        self._dx_new = np.empty(m)
        self.fingerprint = self._fingerprint()
        self._fast = self._compiled_step()
        self._lock = threading.Lock()  # one step (or state change) at a time
        self.reset()

    def _setup_guard(self, rate_hz: Any, max_dt: Any, q_bounds: Any, qd_limit: Any) -> None:
        """Check and store the clock (rate_hz, max_dt) and the plausibility bounds."""
        n = self.dof

        def positive(name: str, v: Any, allow_inf: bool) -> float:
            try:
                f = float(v) if _is_real(v) else math.nan
            except OverflowError:
                f = math.inf
            if not f > 0 or (not allow_inf and not math.isfinite(f)):
                raise AdaptarmError(
                    f"{name} must be a positive{'' if allow_inf else ' finite'} number, got {v!r}"
                )
            return f

        def vector(name: str, v: Any) -> np.ndarray:
            a = np.asarray(v)
            if a.dtype.kind not in _REAL_KINDS or a.ndim > 1 or (a.ndim == 1 and a.shape != (n,)):
                raise AdaptarmError(f"{name} must be a number or {n} numbers, got {v!r}")
            a = np.broadcast_to(np.asarray(a, dtype=float), (n,)).copy()
            if np.isnan(a).any():
                raise AdaptarmError(f"{name} must not be NaN, got {a.tolist()}")
            return a

        self.rate_hz = positive("rate_hz", DEFAULT_RATE_HZ if rate_hz is None else rate_hz, False)
        self.max_dt = (
            MAX_DT_PERIODS / self.rate_hz if max_dt is None else positive("max_dt", max_dt, True)
        )
        if q_bounds is None:
            q_bounds = getattr(self.model, "joint_limits", None)
        if q_bounds is None:
            lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        else:
            if not (isinstance(q_bounds, (tuple, list)) and len(q_bounds) == 2):
                raise AdaptarmError("q_bounds must be a pair (lower, upper)")
            lo, hi = vector("q_bounds lower", q_bounds[0]), vector("q_bounds upper", q_bounds[1])
            if np.any(lo > hi):
                raise AdaptarmError(f"q_bounds: lower {lo.tolist()} exceeds upper {hi.tolist()}")
        vlim = np.full(n, np.inf) if qd_limit is None else vector("qd_limit", qd_limit)
        if np.any(vlim <= 0):
            raise AdaptarmError(f"qd_limit must be positive, got {vlim.tolist()}")
        for a in (lo, hi, vlim):
            a.setflags(write=False)
        self.q_bounds, self.qd_limit = (lo, hi), vlim
        # what step() compares with (plain floats: a Python loop beats NumPy for n ~ 2..7)
        big = MEASUREMENT_LIMIT
        self._q_lo = [max(v, -big) for v in lo.tolist()]
        self._q_hi = [min(v, big) for v in hi.tolist()]
        self._qd_lim = [min(v, big) for v in vlim.tolist()]

    def _fingerprint(self) -> str:
        """What a checkpoint must have been made by: digests of the model, the gains, the
        filter, the law's options and the clock, ``"model:<hex>;gains:<hex>;..."``."""
        law, model = self.law, self.model
        d = dict(law.describe())
        parts = {
            "model": [
                getattr(model, "name", type(model).__name__),
                self.dof,
                getattr(law, "n_parameters", None),
                law.n_states,
            ],
            "gains": [d.pop(k, None) for k in ("K", "Ki", "Gamma", "A_hat")],
            "filter": d.pop("filter", None),
            "law options": [d.get(k) for k in ("law", "robust", "anti_windup")]
            + [None if self.torque_limit is None else self.torque_limit.tolist()],
            "clock": [self.rate_hz, self.max_dt],
        }
        return ";".join(f"{k}:{_digest(v)}" for k, v in parts.items())

    def _compiled_step(self) -> Callable[[float, Any, Any], np.ndarray] | None:
        """The compiled guarded step (``realtime_step`` of :mod:`adaptarm.realtime._step`, bound to
        the law's kernel set by :func:`step_module`) where
        :func:`adaptarm.jit.capability.supports` finds that the law's kernels reproduce
        it. Returns a callable ``(t, q, qd) -> tau`` on t a float, q and qd float64 arrays
        of shape (n,) of any strides (what :meth:`step` checks), or None where it does not
        apply.

        Every array the step reads or writes is preallocated once in one
        :class:`StepBuffers` (the state x, dx and its candidates are this controller's
        :attr:`_x`, :attr:`_dx`, written in place), so a call unboxes three arrays and one
        structure and makes no views; the trajectory is evaluated inside the call where
        :func:`adaptarm.trajectories.flat_trajectory` knows its class, and the compiled
        overload is called through its entry point, without the dispatcher's type resolution
        (the types are those :meth:`step` has checked).
        """
        from ..jit.capability import supports
        from ..trajectories import TRAJ_PYTHON, flat_trajectory

        law = self.law
        if supports(None, law) is not None:
            return None
        try:
            from ..jit.binding import first_call
            from ..models.kernels import kernels_for, pack_geometry

            ks = kernels_for(law.model)
            assert ks is not None  # has_kernels (above)
            mod = step_module(ks, law)
        except (ImportError, AdaptarmError):
            return None
        n, p = law.dof, law.n_parameters
        if mod._FIXED and (n, p) != (mod._N, mod._P):  # a fixed-size step of another size
            return None
        code, *flat = flat_trajectory(self.trajectory)
        v = np.empty

        def own_work(L: Any) -> Any:  # the law's numbers, with a scratch of this controller's own
            return L._replace(work=np.zeros_like(L.work))

        tau, ref = v(n), v((3, n))  # the structure holds these very arrays (shared memory)
        from ..control.law import Law

        # a law of its own: a structure typed for its constants (the built-ins' is cached)
        own = isinstance(law, Law) and not law.builtin
        make = _new_own_step_buffers if own else _new_step_buffers
        S = make(
            self._x,
            self._dx,
            self._x_new,
            self._dx_new,
            tau,
            v(n),
            v(n),
            v(n),
            v(n),
            v(n),
            v(n),
            v((n, p)),
            ref,
            pack_geometry(ks.geometry(law.model)),
            own_work(law.arrays()),
            np.zeros(0) if self.torque_limit is None else self.torque_limit.copy(),
            np.array(self._q_lo),
            np.array(self._q_hi),
            np.array(self._qd_lim),
            (np.int64(code), *flat),
        )
        kernel = mod.realtime_step
        # q, qd of any layout ('A'): a view such as q[::2] needs no copy, and step() does
        # not read the arrays' flags (a flags object per array and call)
        vec = numba.types.float64[:]
        sig = (numba.types.float64, numba.types.float64, vec, vec, numba.typeof(S))
        with first_call(mod, kernel):
            kernel.compile(sig)
        entry = kernel.overloads[sig].entry_point
        traj = self.trajectory if code == TRAJ_PYTHON else None
        self._buffers = S
        # what step() calls itself (a Python call less per step); fast is the same step
        self._entry, self._tau, self._ref, self._own_traj = entry, tau, ref, traj

        def fast(t: float, q: Any, qd: Any) -> np.ndarray:
            last = self._t
            return self._compiled_core(t, -1.0 if last is None else t - last, q, qd)

        return fast

    def _compiled_core(self, t: float, dt: float, q: Any, qd: Any) -> np.ndarray:
        """The compiled step on checked inputs (``dt`` < 0 on the first step): raises on a
        non-zero code, else commits the time and returns a copy of tau."""
        traj = self._own_traj
        if traj is not None:  # a trajectory of its own: evaluated in Python into the buffer
            r = traj(t)
            ref = self._ref
            ref[0], ref[1], ref[2] = r.q_d, r.qd_d, r.qdd_d
        code = self._entry(t, dt, q, qd, self._buffers)
        if code:
            self._compiled_error(code, t, q, qd)
        self._t = t
        return self._tau.copy()

    def _compiled_error(self, code: int, t: float, q: Any, qd: Any) -> AdaptarmError:
        if code == 2:
            raise ControllerFault(
                f"control law gave a non-finite torque or state derivative at t = {t} s"
            )
        raise self._range_error(q, qd)

    # -------------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Back to the initial state x(0) = [0, P_hat(0), 0]; the next step initialises."""
        with self._lock:
            self._x[:] = self.law.initial_state()
            self._dx[:] = 0.0
            self._t = None
            self._resumed = False

    def resume(self, t: float) -> None:
        """Go on after a pause: re-anchor the clock at t without integrating over the gap.

        Keeps z, P_hat and the filter state x_f, drops the pending derivative (the one of the
        last step before the pause), and sets the time of the last step to t (any finite
        time, also earlier, e.g. after a clock reset). The next step may be at t itself or up
        to ``max_dt`` later; it integrates nothing and evaluates the law at its measurement,
        like the first step after :meth:`reset`.
        """
        if type(t) is not float:
            t = self._time(t)
        if not math.isfinite(t):
            raise MeasurementError(f"resume: t = {t} is not finite")
        with self._lock:
            self._dx[:] = 0.0
            self._t = t
            self._resumed = True

    def state(self) -> ControllerState:
        """A copy of the current state (a checkpoint)."""
        with self._lock:
            return ControllerState(self._t, self._x.copy(), self._dx.copy(), self.fingerprint)

    def restore(self, state: ControllerState) -> None:
        """Resume from a checkpoint made by :meth:`state` of an identical controller.

        Refuses (:class:`CheckpointError`, one line naming what differs, nothing changes) a
        checkpoint without this controller's :attr:`fingerprint` (other model, gains, filter,
        law options or clock), a t that is not a finite real number or None, and x, dx that are
        not finite float64 arrays of this controller's shape. The controller copies the arrays.
        """
        if not isinstance(state, ControllerState):
            raise CheckpointError(
                f"checkpoint must be a ControllerState, got {type(state).__name__}"
            )
        fp = state.fingerprint
        if fp != self.fingerprint:
            if not isinstance(fp, str):
                raise CheckpointError("checkpoint has no controller fingerprint")
            mine = dict(p.split(":", 1) for p in self.fingerprint.split(";"))
            theirs = dict(p.split(":", 1) for p in fp.split(";") if ":" in p)
            differ = [k for k in mine if theirs.get(k) != mine[k]] or ["fingerprint"]
            raise CheckpointError(
                f"checkpoint was made by another controller: its {', '.join(differ)} differ"
            )
        t = _checkpoint_time(state.t, "None")
        if t is not None and not math.isfinite(t):
            raise CheckpointError(f"checkpoint t = {t} is not finite")
        for name, a, own in (("x", state.x, self._x), ("dx", state.dx, self._dx)):
            if not isinstance(a, np.ndarray) or a.dtype != _F64:
                raise CheckpointError(
                    f"checkpoint {name} must be a float64 array, got {_type_name(a)}"
                )
            if a.shape != own.shape:
                raise CheckpointError(
                    f"checkpoint {name} has shape {a.shape}, this controller {own.shape}"
                )
            if not np.isfinite(a).all():
                raise CheckpointError(f"checkpoint {name} is not finite")
        with self._lock:
            self._x[:] = state.x
            self._dx[:] = state.dx
            self._t = t
            self._resumed = False

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles are rebuilt from the configuration and :meth:`state`.

        ``copy.copy``, ``copy.deepcopy`` and ``pickle`` give a controller with buffers of its
        own (the compiled step's included), restored from :meth:`state` (and re-anchored by
        :meth:`resume` where the original was), so it goes on exactly like the original and
        stepping one never moves the other. A shallow copy shares the law, model and
        trajectory, which the controller only reads.
        """
        options = dict(
            torque_limit="none" if self.torque_limit is None else self.torque_limit,
            rate_hz=self.rate_hz,
            max_dt=self.max_dt,
            q_bounds=self.q_bounds,
            qd_limit=self.qd_limit,
        )
        with self._lock:
            resumed = self._resumed
            state = ControllerState(self._t, self._x.copy(), self._dx.copy(), self.fingerprint)
        return (
            _rebuild,
            (
                self.law,
                self.trajectory,
                options,
                getattr(self, "_excitation_settings", None),
                state,
                resumed,
            ),
        )

    def __repr__(self) -> str:
        limit = (
            "none"
            if self.torque_limit is None
            else "[" + ", ".join(f"{v:g}" for v in self.torque_limit.tolist()) + "]"
        )
        name = getattr(self.model, "name", type(self.model).__name__)
        return (
            f"<Controller {name}: {self.dof} joints, {type(self.law).__name__}, "
            f"rate_hz={self.rate_hz:g}, torque_limit={limit}>"
        )

    @property
    def t(self) -> float | None:
        """Time of the last step (or of :meth:`resume`), s; None after :meth:`reset`."""
        return self._t

    @property
    def P_hat(self) -> np.ndarray:
        """Current parameter estimate (a copy)."""
        return self._x[self.law.slice_P_hat].copy()

    @property
    def z(self) -> np.ndarray:
        """Current integral of r (a copy)."""
        return self._x[self.law.slice_z].copy()

    def excited(self) -> np.ndarray:
        """Per row: whether the desired trajectory has excited its parameters by the last step
        (some window of :mod:`adaptarm.analysis.excitation` ending by then; a scenario's
        ``drift_monitor.excitation_window`` and ``excitation_threshold``), shape (n,). A call
        examines at most the windows ending in the last window before the last step
        (:class:`~adaptarm.analysis.excitation.ExcitationTracker`): its cost is bounded by the
        window, whatever the clock (a Unix time, a late :meth:`resume`)."""
        if getattr(self, "_excitation", None) is None:
            from ..analysis.excitation import ExcitationTracker

            window, threshold = getattr(self, "_excitation_settings", (None, None))
            kw = {} if window is None else dict(window=window, threshold=threshold)
            self._excitation = ExcitationTracker(self.trajectory, self.model, **kw)
        return self._excitation.update(0.0 if self._t is None else self._t)

    def ratio_estimate(self) -> np.ndarray:
        """Drift monitor: the current estimate of a_i / a_1 from the shared copies in P_hat
        (Eq. 24; :func:`adaptarm.analysis.drift.ratio_estimate`); NaN for a joint not linked
        to joint 1 by copies whose rows have both been excited (:meth:`excited`)."""
        from ..analysis.drift import ratio_estimate

        return ratio_estimate(
            self._x[self.law.slice_P_hat], self.model, self.law.A_hat, self.excited()
        )

    def drifted(self, tolerance: float, expected_ratio: Any = None) -> np.ndarray:
        """Drift monitor flags: True for a joint whose estimated a_i / a_1 differs from
        ``expected_ratio`` (default the controller's belief ahat_i / ahat_1) by more than
        ``tolerance`` (relative). A joint without an estimate (not excited) is not flagged."""
        A_hat = self.law.A_hat
        expected = A_hat / A_hat[0] if expected_ratio is None else np.asarray(expected_ratio, float)
        with np.errstate(invalid="ignore"):
            return np.abs(self.ratio_estimate() / expected - 1.0) > tolerance

    # ------------------------------------------------------------------------------- guard
    def _time(self, t: Any) -> float:
        """t as a float, or MeasurementError (strings, booleans, complex, arrays refused)."""
        if not _is_real(t):
            raise MeasurementError(f"t must be a real number, got {_type_name(t)}")
        try:
            return float(t)
        except OverflowError:
            raise MeasurementError(f"t = {t} is out of the float range") from None

    def _vector(self, v: Any, name: str, buf: np.ndarray) -> np.ndarray:
        """The general path of the measurement check: v as a float64 array of shape (n,)
        (in ``buf``), or MeasurementError. Only real numbers: no strings, booleans, complex
        numbers or objects, which NumPy would otherwise convert."""
        n = self.dof
        if isinstance(v, (list, tuple)):
            if len(v) != n:
                raise MeasurementError(f"{name} must have {n} entries, got {len(v)}")
            for i, e in enumerate(v):
                if type(e) is not float and not _is_real(e):
                    raise MeasurementError(
                        f"{name}[{i}] must be a real number, got {_type_name(e)}"
                    )
            try:
                with np.errstate(over="ignore"):  # a float128 beyond float64: inf, refused below
                    buf[:] = v
            except OverflowError:
                raise MeasurementError(f"{name} is out of the float range") from None
            return buf
        if isinstance(v, (str, bytes)):
            raise MeasurementError(f"{name} must be {n} real numbers, got {type(v).__name__}")
        try:
            a = np.asarray(v)
        except Exception:  # an object NumPy cannot read: not a measurement
            raise MeasurementError(
                f"{name} must be {n} real numbers, got {_type_name(v)}"
            ) from None
        if a.dtype.kind not in _REAL_KINDS:
            raise MeasurementError(f"{name} must hold real numbers, got {_type_name(a)}")
        if a.shape != self._shape:
            raise MeasurementError(f"{name} must have shape ({n},), got {a.shape}")
        with np.errstate(over="ignore"):  # float128 beyond float64 becomes inf, refused below
            buf[:] = a
        return buf

    def _range_error(self, q: np.ndarray, qd: np.ndarray) -> MeasurementError:
        """The message for a measurement outside the plausible range (first offending entry)."""
        for name, v, lo, hi, unit in (
            ("q", q, self._q_lo, self._q_hi, "rad"),
            ("qd", qd, [-x for x in self._qd_lim], self._qd_lim, "rad/s"),
        ):
            for i, (e, a, b) in enumerate(zip(v.tolist(), lo, hi, strict=True)):
                if not math.isfinite(e):
                    return MeasurementError(f"measurement {name}[{i}] = {e} is not finite")
                if not a <= e <= b:
                    return MeasurementError(
                        f"measurement {name}[{i}] = {e:.6g} {unit} is outside the plausible range "
                        f"[{a:.6g}, {b:.6g}]"
                    )
        return MeasurementError("measurement out of range")  # not reached

    def _check_range(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Raise the range error of a measurement outside the plausible bounds (or not finite)."""
        for e, lo, hi in zip(q.tolist(), self._q_lo, self._q_hi, strict=True):
            if not lo <= e <= hi:  # also False for NaN
                raise self._range_error(q, qd)
        for e, lim in zip(qd.tolist(), self._qd_lim, strict=True):
            if not -lim <= e <= lim:
                raise self._range_error(q, qd)

    def _time_error(self, t: float, last: float) -> MeasurementError:
        if not math.isfinite(t):
            return MeasurementError(f"measurement t = {t} is not finite")
        if t <= last:
            word = "the time of" if t == last else "earlier than"
            return MeasurementError(f"t = {t} s is {word} the last step ({last} s)")
        return MeasurementError(
            f"t = {t} s is {t - last:.6g} s after the last step ({last} s), more than max_dt = "
            f"{self.max_dt:.6g} s: a clock glitch or a pause "
            "(call resume(t) to go on after a pause)"
        )

    # --------------------------------------------------------------------------------- step
    def step(self, t: float, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """One control step: the torque to apply from t until the next step.

        Parameters
        ----------
        t : float
            Time of the measurement, s: later than the last step by at most ``max_dt``
            (after :meth:`resume`, the resume time itself is also accepted).
        q, qd : array_like, shape (n,)
            Measured joint positions (rad) and velocities (rad/s): real numbers (NumPy real
            arrays or lists of real numbers), finite and within the plausible bounds.

        Returns
        -------
        tau : ndarray, shape (n,)
            Finite commanded torque, N m (clipped to ``torque_limit`` where set).

        Raises
        ------
        MeasurementError
            t, q or qd not real, of the wrong length, non-finite or implausible, t not after
            the last step or more than ``max_dt`` after it; nothing changes.
        ControllerFault
            The law produced a non-finite value; nothing changes.

        Notes
        -----
        Safe under concurrent callers: a lock makes calls from several threads take turns
        (the measurement check, the compiled step and the commit of the new state and time
        are one unit), so each call sees the state and time the previous one committed and
        the time guard applies across threads. :meth:`reset`, :meth:`resume`,
        :meth:`restore` and :meth:`state` take the same lock.
        """
        with self._lock:  # concurrent callers take turns: each sees the last commit
            # the cheap checks first: exact types (any strides), then one pass over the plain floats
            if type(t) is not float:
                t = self._time(t)
            shape = self._shape
            if not (type(q) is np.ndarray and q.dtype is _F64 and q.shape == shape):
                q = self._vector(q, "q", self._q)
            if not (type(qd) is np.ndarray and qd.dtype is _F64 and qd.shape == shape):
                qd = self._vector(qd, "qd", self._qd)
            fast = self._fast
            if fast is None:  # the compiled step checks the bounds itself
                self._check_range(q, qd)
            last = self._t
            if last is None:
                if not math.isfinite(t):
                    raise MeasurementError(f"measurement t = {t} is not finite")
                dt = -1.0
            else:
                dt = t - last
                if not 0.0 < dt <= self.max_dt and not (self._resumed and t == last):
                    if fast is not None:  # the bounds come first, as on the Python path
                        self._check_range(q, qd)
                    raise self._time_error(t, last)
            # one compiled call: bounds, reference, Euler, Eqs. (17), (18), (23)
            if fast is not None:
                if self._own_traj is None:
                    code = self._entry(t, dt, q, qd, self._buffers)
                    if code:
                        self._compiled_error(code, t, q, qd)
                    self._t = t
                    tau = self._tau.copy()
                else:
                    tau = self._compiled_core(t, dt, q, qd)
            else:
                tau = self._core(t, q, qd)
            self._resumed = False
            return tau

    def _core(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The numeric step on checked inputs: Euler update, projection, law, clip, commit.

        Writes the candidate state into a scratch buffer and commits it only when the torque,
        the derivative and the state are finite. This is the one place a compiled kernel
        would replace (the compiled step checks tau and the derivative; a non-finite candidate
        state always gives a non-finite tau there, since Psi_j * inf is inf or NaN).
        """
        x = self._x_new
        with np.errstate(all="ignore"):  # overflow is caught below as a fault, not a warning
            if self._t is None:
                x[:] = self._x
            else:
                euler_update_jit(self._x, self._dx, t - self._t, x)
                self.law.post_update(x)
            tau, dx = self.law.evaluate(t, q, qd, self.trajectory(t), x)
            limit, neg_limit = self.torque_limit, self._neg_limit
            if limit is not None and neg_limit is not None:  # both or neither
                tau = np.minimum(np.maximum(tau, neg_limit), limit)
        if not (np.isfinite(tau).all() and np.isfinite(dx).all() and np.isfinite(x).all()):
            raise ControllerFault(f"control law gave a non-finite torque or state at t = {t} s")
        self._x_new, self._x = self._x, x
        self._dx[:] = dx
        self._t = t
        return tau


def _torque_limit(model: RobotModel, value: Any) -> np.ndarray | None:
    """The controller's torque limit: ``value`` (inf: none for that joint), by default the
    model's ``torque_limits`` (a URDF's efforts) where it has them; None for ``"none"`` or
    where no joint is limited."""
    if value is None:
        value = getattr(model, "torque_limits", None)
    elif isinstance(value, str):
        if value != "none":
            raise AdaptarmError(f"torque_limit must be numbers or 'none', got {value!r}")
        value = None
    if value is None:
        return None
    from .._checks import limit_vector

    limit = limit_vector("torque_limit", value, model.dof)
    return None if np.isinf(limit).all() else limit


def _rebuild(
    law: ControlLaw,
    trajectory: Callable[[float], Reference],
    options: dict[str, Any],
    excitation_settings: Any,
    state: ControllerState,
    resumed: bool,
) -> Controller:
    """A :class:`Controller` of ``law`` in ``state`` (what :meth:`Controller.__reduce__` gives
    copies and pickles): built by :meth:`Controller.from_law`, then restored."""
    ctrl = Controller.from_law(law, trajectory, **options)
    if excitation_settings is not None:
        ctrl._excitation_settings = excitation_settings
    ctrl.restore(state)
    if resumed:
        assert state.t is not None  # a resumed state was stepped
        ctrl.resume(state.t)
    return ctrl


__all__ = [
    "Controller",
    "ControllerState",
    "MeasurementError",
    "ControllerFault",
    "CheckpointError",
    "MAX_DT_PERIODS",
    "MEASUREMENT_LIMIT",
]
