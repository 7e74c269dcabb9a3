"""The result of a closed-loop run: every signal, the scenario that made it, solver statistics.

A :class:`Result` is immutable all the way down: its arrays are read-only views of an
immutable buffer (``setflags(write=True)`` raises ValueError), and its mappings (``scenario``,
``controller``, ``solver``, ``extra``) are :class:`FrozenDict` with tuples in place of lists.
:func:`to_plain` gives an ordinary, mutable copy (dicts, lists, arrays).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._frozen import FrozenDict as FrozenDict
from .._frozen import _Frozen, _is_frozen  # noqa: F401  (the Result's own freezing)
from .._frozen import freeze as freeze
from .._frozen import frozen_array as frozen_array
from .._frozen import frozen_buffer as frozen_buffer
from .._frozen import to_plain as to_plain

_MAPPINGS = ("controller", "scenario", "solver")


def _frozen_extra(extra: Mapping[str, Any]) -> _Frozen:
    """A Result's ``extra``: each series a :func:`frozen_array` (float)."""
    return _Frozen({k: frozen_array(v) for k, v in extra.items()})


@dataclass(frozen=True)
class Result:
    """Immutable record of one closed-loop simulation.

    Time series are sampled on the output grid ``t`` (shape (N,)); joint signals have shape
    (N, n), parameter estimates (N, p).

    Attributes
    ----------
    t : time, s
    q, qd : joint positions (rad) and velocities (rad/s)
    q_d, qd_d, qdd_d : desired trajectory and its derivatives
    e, r : tracking error e = q_d - q (Eq. 1) and composite error r (Eq. 2)
    tau : commanded torque, N m (before the plant's input scaling A)
    P_hat : parameter estimates
    z : integral of r
    V : Lyapunov function of Eq. (A1) (NaN where it is not defined: no adaptation)
    parameter_names : labels of P
    block_sizes : number of parameters of each row's block p_i (Eq. 7)
    true_parameters : the plant's true P (row-decoupled)
    target_parameters : M(A_hat A^-1) P, the limit of P_hat under persistent excitation (Eq. 24)
    input_scaling : true A at t = 0
    parameter_change_at : time from which the true parameters are ``true_parameters_after``
        (a payload attached to the last link), or None; ``true_parameters`` and
        ``target_parameters`` then hold before it (:meth:`true_parameters_at`,
        :meth:`target_parameters_at` give the piecewise values)
    true_parameters_after, target_parameters_after : P' and M(A_hat A^-1) P' from
        ``parameter_change_at`` on (None without a change)
    input_scaling_estimate : A_hat
    controller : gains and settings of the controller (read-only mapping)
    scenario : the validated scenario (read-only mapping) that made the run, or None
    solver : integrator statistics (method, nfev, success, message, ...; read-only)
    extra : further named time series that an engine or analysis adds (read-only mapping)
    version : adaptarm version
    block_sizes : number of parameters of each row's block
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    qdd_d: np.ndarray
    e: np.ndarray
    r: np.ndarray
    tau: np.ndarray
    P_hat: np.ndarray
    z: np.ndarray
    V: np.ndarray
    parameter_names: tuple[str, ...]
    true_parameters: np.ndarray
    target_parameters: np.ndarray
    input_scaling: np.ndarray
    input_scaling_estimate: np.ndarray
    controller: dict[str, Any]
    scenario: dict[str, Any] | None = None
    solver: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    version: str = ""
    block_sizes: tuple[int, ...] = ()
    parameter_change_at: float | None = None
    true_parameters_after: np.ndarray | None = None
    target_parameters_after: np.ndarray | None = None

    def __post_init__(self):
        d = self.__dict__  # a frozen dataclass: its fields are set through __dict__ here
        names = (
            _ARRAY_FIELDS if type(self) is Result else [f.name for f in dataclasses.fields(self)]
        )  # (a subclass's own fields)
        for name in names:
            v = d[name]
            if isinstance(v, np.ndarray):
                d[name] = frozen_array(v)
        for name in _MAPPINGS:
            v = d[name]
            if v is not None and type(v) is not _Frozen:
                d[name] = freeze(v)
        if type(self.extra) is not _Frozen:
            d["extra"] = _frozen_extra(self.extra)
        if type(self.parameter_names) is not tuple:
            d["parameter_names"] = tuple(self.parameter_names)
        if type(self.block_sizes) is not tuple:
            d["block_sizes"] = tuple(self.block_sizes)

    def with_extra(self, extra: Mapping[str, Any]) -> Result:
        """This Result with ``extra`` in place of its own (what ``dataclasses.replace(self,
        extra=extra)`` gives, without freezing again the fields that are frozen already:
        only the new arrays of ``extra`` are copied)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "extra", _frozen_extra(extra))
        return out

    def __reduce__(self):
        # through __init__, so that an unpickled or copied Result is frozen too
        return (type(self), tuple(getattr(self, f.name) for f in dataclasses.fields(self)))

    def _piecewise(self, before, after, t):
        t = np.asarray(t, float)
        if self.parameter_change_at is None:
            return np.broadcast_to(before, t.shape + before.shape).copy()
        return np.where((t >= self.parameter_change_at)[..., None], after, before)

    def true_parameters_at(self, t) -> np.ndarray:
        """The true P at time(s) t, shape (p,) or (N, p): ``true_parameters`` before
        ``parameter_change_at``, ``true_parameters_after`` from then on."""
        return self._piecewise(self.true_parameters, self.true_parameters_after, t)

    def target_parameters_at(self, t) -> np.ndarray:
        """M(A_hat A^-1) P at time(s) t (Eq. 24), piecewise like :meth:`true_parameters_at`."""
        return self._piecewise(self.target_parameters, self.target_parameters_after, t)

    @property
    def dof(self) -> int:
        return int(self.q.shape[1])

    @property
    def n_parameters(self) -> int:
        return int(self.P_hat.shape[1])

    def metrics(self) -> dict[str, Any]:
        """Summary metrics, the content of metrics.json
        (:func:`adaptarm.simulation.summary.result_metrics`)."""
        from .summary import result_metrics

        return result_metrics(self)

    def input_scaling_series(self) -> np.ndarray:
        """The true A (its diagonal) at every output time, shape (N, n): ``input_scaling``
        throughout, or the plant's changing A where it has one (``extra["input_scaling"]``)."""
        A_t = self.extra.get("input_scaling") if self.extra else None
        if A_t is not None:
            return np.array(A_t, dtype=float)
        return np.broadcast_to(
            np.asarray(self.input_scaling, float), (self.t.size, self.dof)
        ).copy()

    def target_parameters_series(self) -> np.ndarray:
        """M(A_hat A(t)^-1) P(t) (Eq. 24) at every output time, shape (N, p): the limit of
        P_hat for the truth in force at t, piecewise after a payload change
        (:meth:`target_parameters_at`) and rescaled, where A changes, from the A at t = 0 to
        the A at t (M(L) of Eq. 10 scales block i by l_i: the factors multiply)."""
        target = self.target_parameters_at(self.t)
        if not (self.extra and "input_scaling" in self.extra) or not self.block_sizes:
            return target
        rows = np.repeat(np.arange(len(self.block_sizes)), self.block_sizes)
        ratio = np.asarray(self.input_scaling, float)[None, :] / self.input_scaling_series()
        return target * ratio[:, rows]

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Header and (N, columns) table in the order of ``timeseries.csv``.

        ``t``, then per joint i: ``q_i, qd_i, q_d_i, qd_d_i, e_i, r_i, tau_i``, then ``P_hat_j``,
        then ``V``, then per joint ``z_i`` (the integral of r_i, rad) and ``a_i`` (the true
        input scaling at t), then the true parameters ``P_true_j`` and the target
        ``P_target_j`` = M(A_hat A^-1) P (Eq. 24) at t (both piecewise after a payload change,
        the target also after a change of A; :meth:`target_parameters_series`). One table at
        any size (3 p + 9 n + 2 columns: 464 for the UR5's 136 parameters), so that each
        estimate sits beside its target.
        """
        n, p = self.dof, self.n_parameters
        names = ["t"]
        cols = [self.t[:, None]]
        for i in range(n):
            for key in ("q", "qd", "q_d", "qd_d", "e", "r", "tau"):
                names.append(f"{key}_{i + 1}")
                cols.append(getattr(self, key)[:, i : i + 1])
        names += [f"P_hat_{j + 1}" for j in range(p)]
        cols.append(self.P_hat)
        names.append("V")
        cols.append(self.V[:, None])
        names += [f"z_{i + 1}" for i in range(n)] + [f"a_{i + 1}" for i in range(n)]
        cols += [self.z, self.input_scaling_series()]
        names += [f"P_true_{j + 1}" for j in range(p)] + [f"P_target_{j + 1}" for j in range(p)]
        cols += [self.true_parameters_at(self.t), self.target_parameters_series()]
        return names, np.hstack(cols)


#: the Result's array fields (each kept as a :func:`frozen_array`; the optional ones may be None)
_ARRAY_FIELDS = (
    "t",
    "q",
    "qd",
    "q_d",
    "qd_d",
    "qdd_d",
    "e",
    "r",
    "tau",
    "P_hat",
    "z",
    "V",
    "true_parameters",
    "target_parameters",
    "input_scaling",
    "input_scaling_estimate",
    "true_parameters_after",
    "target_parameters_after",
)


def _input_scaling_series(plant, t) -> np.ndarray:
    """A(t) of a plant whose A changes on the grid ``t``, (N, n): ``plant.input_scaling_at``
    at every point, or (a fault plant's actuators, same kernel) in one compiled call."""
    act = getattr(plant, "_act", None)
    if act is None or getattr(plant, "_t_A", True) is not None:
        return np.array([plant.input_scaling_at(float(tk)) for tk in t])
    from ..plants.kernels import input_scaling_grid

    out = np.empty((len(t), plant.dof))
    input_scaling_grid(
        np.ascontiguousarray(t, dtype=float),
        act["A0"],
        act["a_kind"],
        act["a_at"],
        act["a_to"],
        act["a_duration"],
        out,
    )
    return out


def build_result(
    *,
    t,
    q,
    qd,
    X,
    ref,
    e,
    r,
    tau,
    V,
    plant,
    controller,
    true_model=None,
    scenario=None,
    solver=None,
    version: str = "",
    extra=None,
) -> Result:
    """The one :class:`Result` builder every engine calls with its raw arrays.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Output grid.
    q, qd : ndarray, shape (N, n)
        Plant state on the grid.
    X : ndarray, shape (N, n_states)
        Controller state [z, P_hat, x_f] on the grid.
    ref : tuple of ndarray, shape (N, n)
        (q_d, q_d', q_d'') on the grid.
    e, r, tau : ndarray, shape (N, n)
        Error signals (Eqs. 1, 2) of the true state and the torque applied from each point on.
    V : ndarray, shape (N,)
        V of Eq. (A1) (NaN where undefined).
    plant, controller
        The objects that ran; the metadata (true and target parameters, names, block sizes, A,
        A_hat, the controller's description, a changing A in ``extra["input_scaling"]``) is
        taken from them here and only here, so it cannot differ by engine.
    true_model : RobotModel, optional
        The plant's true model (default ``plant.model`` where it exists).
    scenario, solver, version, extra
        Stored as they are (``extra`` gains ``input_scaling`` for a plant whose A changes).

    Returns
    -------
    Result
        With ``parameter_change_at`` and the true and target parameters after it (in the true
        model's layout, :func:`adaptarm.models.payload.with_payload`) for a plant with a
        payload (``plant.payload``).
    """
    extra = dict(extra or {})
    change = {}
    law_extra = getattr(controller, "result_extra", None)  # signals of the law's own states
    if law_extra is not None:
        extra.update(law_extra(X, t))
    if getattr(plant, "input_scaling_change", None) is not None:
        extra["input_scaling"] = _input_scaling_series(plant, t)
    model = true_model if true_model is not None else getattr(plant, "model", None)
    A = np.asarray(plant.input_scaling, float)
    if model is not None:
        P = np.asarray(model.parameters, float)
        target = P * model.block_scaling(controller.A_hat / A)
        names = tuple(model.parameter_names)
        sizes = tuple(blk.stop - blk.start for blk in model.blocks)
        payload = getattr(plant, "payload", None)
        if payload is not None:
            from ..models.payload import with_payload

            P_after = np.asarray(with_payload(model, payload).parameters, float)
            change = dict(
                parameter_change_at=payload.at,
                true_parameters_after=P_after,
                target_parameters_after=(P_after * model.block_scaling(controller.A_hat / A)),
            )
    else:
        P = np.full(controller.n_parameters, np.nan)
        target = P
        names = tuple(f"p{j + 1}" for j in range(controller.n_parameters))
        sizes = tuple(blk.stop - blk.start for blk in controller.model.blocks)
    return Result(
        t=t,
        q=q,
        qd=qd,
        q_d=ref[0],
        qd_d=ref[1],
        qdd_d=ref[2],
        e=e,
        r=r,
        tau=tau,
        P_hat=X[:, controller.slice_P_hat],
        z=X[:, controller.slice_z],
        V=V,
        parameter_names=names,
        true_parameters=P,
        target_parameters=target,
        input_scaling=A,
        input_scaling_estimate=controller.A_hat,
        controller=controller.describe(),
        scenario=scenario,
        solver=dict(solver or {}),
        extra=extra,
        version=version,
        block_sizes=sizes,
        **change,
    )
