"""Common structure of adaptarm's controllers.

A controller is a system with its own state

    x = [z, P_hat, x_f, x_law],   z = integral_0^t r,  P_hat the parameter estimate,
                                  x_f the filter state, x_law the law's own (often none),

and two pure functions of (t, measurement, reference, state): its output ``tau`` and its state
derivative. Gains are fixed when it is made; it never mutates itself while a run goes on.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ModelError
from ..models.base import RobotModel
from ..signals import Reference
from . import kernels as kn
from .filters import ErrorFilter
from .gains import positive_vector


class Signals(NamedTuple):
    """Error signals of Eqs. (1)-(3) at one instant."""

    e: np.ndarray
    ed: np.ndarray
    r: np.ndarray
    qr_d: np.ndarray
    qr_dd: np.ndarray


#: the integer fields of a LawArrays (the other scalars are floats)
_INT_FIELDS = frozenset(("law", "gamma_mode", "robust", "windup", "ls", "n_stack"))
_DEFAULTS: dict[tuple[int, int], dict] = {}


def _law_defaults(n: int, p: int) -> dict:
    """The zero (or off) fields of a LawArrays of n joints and p parameters: read-only arrays
    that every law of that size shares (made once)."""
    d = _DEFAULTS.get((n, p))
    if d is None:
        zn, zp, znn, zpp, tl = (
            np.zeros(n),
            np.zeros(p),
            np.zeros((n, n)),
            np.zeros((p, p)),
            np.full(n, np.inf),
        )
        for a in (zn, zp, znn, zpp, tl):
            a.setflags(write=False)
        d = _DEFAULTS[(n, p)] = dict(
            lam_f=0.0,
            kappa=0.0,
            ls=0,
            n_stack=0,
            record_tol=0.0,
            law=kn.LAW_ADAPTIVE,
            K=znn,
            Ki=znn,
            Kp=znn,
            Kv=znn,
            gamma_mode=kn.GAMMA_FROZEN,
            Gamma=zpp,
            robust=kn.ROBUST_NONE,
            robust_gain=0.0,
            P_hat0=zp,
            lower=zp,
            upper=zp,
            eps=zp,
            width=zn,
            windup=kn.WINDUP_NONE,
            torque_limit=tl,
        )
    return d


#: the scenario's names of a controller's keywords -> the names the classes had first (both
#: work; :func:`scenario_names`)
ALIASES = {
    "gamma": "Gamma",
    "initial_parameters": "P_hat0",
    "input_scaling_estimate": "A_hat",
    "prediction_filter": "lam_f",
    "prediction_gain": "kappa",
}


def scenario_names(init):
    """Let a controller's ``__init__`` take the scenario's key names (``gamma``,
    ``initial_parameters``, ``input_scaling_estimate``, ``prediction_filter``,
    ``prediction_gain``) for its keywords ``Gamma``, ``P_hat0``, ``A_hat``, ``lam_f``,
    ``kappa``; giving both names of one keyword is a ModelError."""
    import functools

    @functools.wraps(init)
    def wrapper(self, *args, **kwargs):
        for new, old in ALIASES.items():
            if new in kwargs:
                if old in kwargs:
                    raise ModelError(f"give {new} or {old}, not both")
                kwargs[old] = kwargs.pop(new)
        return init(self, *args, **kwargs)

    return wrapper


class Controller:
    """Base class: state layout, error signals and the fixed actuator guess A_hat.

    Parameters
    ----------
    model : RobotModel
        The controller's own model (structure and regressor); its ``parameters`` are the truth
        and are NOT used by the adaptive law.
    A_hat : array_like, shape (n,) or scalar
        Fixed diagonal guess of the input scaling A, never adapted (Eq. 17); also by the
        scenario's name ``input_scaling_estimate``.
    filter : ErrorFilter or dict, optional
        H(s) of Eq. (2), or a scenario's filter table (``{"lambda": 5.0}``); default
        1/(s + 5).
    """

    law = "base"
    #: P_hat(0), set by each law that adapts (the state's P_hat block starts there)
    P_hat0: np.ndarray

    def __init__(self, model: RobotModel, *, A_hat=1.0, filter: ErrorFilter | None = None):
        self.model = model
        self.dof = n = model.dof
        self.n_parameters = p = model.n_parameters
        self.A_hat = positive_vector("A_hat (input_scaling_estimate)", A_hat, n)
        self.A_hat_inv = 1.0 / self.A_hat
        if filter is not None and not isinstance(filter, ErrorFilter):
            filter = ErrorFilter.from_table(filter, n)  # a scenario's table, {"lambda": 5.0}
        self.filter = filter if filter is not None else ErrorFilter.first_order(5.0, n)
        if self.filter.dof != n:
            raise ValueError(f"filter has {self.filter.dof} channels, model has {n} joints")
        m = self.filter.order
        self.slice_z = slice(0, n)
        self.slice_P_hat = slice(n, n + p)
        self.slice_x_f = slice(n + p, n + p + m)
        #: the law's own states after x_f (filters and stacks of the prediction-error laws)
        self.slice_law = slice(n + p + m, n + p + m)
        self.n_states = n + p + m

    def _law_states(self, k: int) -> None:
        """Give the law k states of its own after x_f (x = [z, P_hat, x_f, x_law])."""
        s = self.slice_x_f.stop
        self.slice_law = slice(s, s + k)
        self.n_states = s + k

    # ------------------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """x(0) = [z = 0, P_hat(0), x_f = 0]."""
        x = np.zeros(self.n_states)
        x[self.slice_P_hat] = self.P_hat0
        return x

    def split(self, x):
        """(z, P_hat, x_f) views of a state vector."""
        return x[self.slice_z], x[self.slice_P_hat], x[self.slice_x_f]

    # ---------------------------------------------------------------------------- signals
    def signals(self, q, qd, ref: Reference, x) -> Signals:
        """e = q_d - q (Eq. 1), r = h^-1 e (Eq. 2), q_r' = q' + r and q_r'' (Eq. 3), by the
        kernel :func:`adaptarm.control.kernels.filter_signals`."""
        out, _ = self.filter.signals(q, qd, ref, np.asarray(x, float)[self.slice_x_f])
        return Signals(*out)

    # ------------------------------------------------------------------ kernels and packing
    #: True on a class whose ``evaluate`` is exactly its kernels (``arrays()`` packs them)
    has_kernels = False

    def kernel_support(self) -> str | None:
        """None when the compiled engines run this law exactly (its kernels and ``arrays()``),
        otherwise the reason. A subclass that overrides ``evaluate`` is not its parent's
        kernel, so it is refused unless it declares ``has_kernels`` itself."""
        cls = type(self)
        if not cls.__dict__.get("has_kernels", False):
            return f"controller {cls.__name__} has no compiled kernel"
        return None

    def _pack(self, **fields) -> kn.LawArrays:
        """A :data:`~adaptarm.control.kernels.LawArrays` with this law's filter and A_hat;
        every other field is zero (or off) unless given."""
        n, p = self.dof, self.n_parameters
        f = self.filter
        base = dict(_law_defaults(n, p))
        own = dict(
            rows=[b.start for b in self.model.blocks] + [p],
            A_hat_inv=self.A_hat_inv,
            c=f.c,
            A_f=f.A_f.reshape(f.order, f.order),
            B_f=f.B_f.reshape(f.order, n),
            C_f=f.C_f.reshape(n, f.order),
        )
        own.update(fields)
        for k, v in own.items():
            if k in _INT_FIELDS:
                base[k] = int(v)
            elif isinstance(v, (np.ndarray, list, tuple)):
                # a copy of the law's own numbers, read-only (the zero defaults are shared)
                v = np.array(v, dtype=float, order="C")
                v.setflags(write=False)
                base[k] = v
            else:
                base[k] = float(v)
        # the kernels' scratch: this law's own, writable
        base["work"] = np.zeros(kn.work_size(n, p) + self._work_memo_size())
        return kn.LawArrays(**base)

    def _work_memo_size(self) -> int:
        """Room a law's kernels keep after their scratch in ``work`` (none by default)."""
        return 0

    def arrays(self) -> kn.LawArrays:
        """The law's numbers for its kernels (computed once; the gains never change)."""
        cached = self.__dict__.get("_arrays")
        if cached is None:
            cached = self._arrays = self._make_arrays()
        return cached

    def _make_arrays(self) -> kn.LawArrays:
        raise NotImplementedError(f"{type(self).__name__} has no kernel arrays")

    def lyapunov_weights(self, model: RobotModel, A):
        """Weights (LKi, ML, Q_inv) of V, Eq. (A1), for the true model and A; None where V is
        not defined for this law (the default: no adaptation)."""
        return None

    # ------------------------------------------------------------------------- the system
    def evaluate(self, t, q, qd, ref: Reference, x):
        """Output and state derivative together, sharing one regressor evaluation.

        Returns
        -------
        tau : ndarray, shape (n,)
        dx : ndarray, shape (n_states,)
        """
        raise NotImplementedError

    def output(self, t, q, qd, ref: Reference, x) -> np.ndarray:
        """Commanded torque tau."""
        return self.evaluate(t, q, qd, ref, x)[0]

    def trace(self, t, q, qd, ref: Reference, X, *, output: bool = True):
        """e, r (Eqs. 1-2) and, with ``output``, tau at each of N times.

        Parameters
        ----------
        t : ndarray, shape (N,)
        q, qd : ndarray, shape (N, n)
        ref : Reference
            (q_d, q_d', q_d''), each of shape (N, n).
        X : ndarray, shape (N, n_states)

        Returns
        -------
        e, r : ndarray, shape (N, n)
        tau : ndarray, shape (N, n), or None without ``output``
        """
        N, n = np.shape(q)
        e = np.empty((N, n))
        r = np.empty((N, n))
        tau = np.empty((N, n)) if output else None
        for k in range(N):
            rk = type(ref)(ref.q_d[k], ref.qd_d[k], ref.qdd_d[k])
            sig = self.signals(q[k], qd[k], rk, X[k])
            e[k] = sig.e
            r[k] = sig.r
            if tau is not None:
                tau[k] = self.output(t[k], q[k], qd[k], rk, X[k])
        return e, r, tau

    def derivative(self, t, q, qd, ref: Reference, x) -> np.ndarray:
        """State derivative x'."""
        return self.evaluate(t, q, qd, ref, x)[1]

    def post_update(self, x: np.ndarray) -> None:
        """Hook called, in place, after each discrete-time (sampled) update of the state x;
        the default does nothing (robust projection clips P_hat here)."""

    def describe(self) -> dict:
        """Gains and settings, for reports and results."""
        return {"law": self.law, "A_hat": self.A_hat.tolist(), "filter": self.filter.description}
