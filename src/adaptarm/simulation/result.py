"""The result of a closed-loop run: every signal, the scenario that made it, solver statistics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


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
    input_scaling_estimate : A_hat
    controller : gains and settings of the controller
    scenario : the validated scenario (plain dict) that made the run, or None
    solver : integrator statistics (method, nfev, success, message, ...)
    extra : further named time series that an engine or analysis adds
    version : adaptarm version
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

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                object.__setattr__(self, f.name, _readonly(v))
        object.__setattr__(self, "extra", {k: _readonly(v) for k, v in self.extra.items()})

    @property
    def dof(self) -> int:
        return int(self.q.shape[1])

    @property
    def n_parameters(self) -> int:
        return int(self.P_hat.shape[1])

    def metrics(self) -> dict[str, Any]:
        """Summary metrics (see :func:`adaptarm.analysis.metrics.compute_metrics`)."""
        from ..analysis.metrics import compute_metrics

        return compute_metrics(self)

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Header and (N, columns) table in the order of ``timeseries.csv``.

        ``t``, then per joint i: ``q_i, qd_i, q_d_i, qd_d_i, e_i, r_i, tau_i``, then ``P_hat_j``,
        then ``V``.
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
        return names, np.hstack(cols)


def build_result(
    *, t, q, qd, X, ref, e, r, tau, V, plant, controller, true_model=None, scenario=None,
    solver=None, version: str = "", extra=None,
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
    """
    extra = dict(extra or {})
    if getattr(plant, "input_scaling_change", None) is not None:
        extra["input_scaling"] = np.array([plant.input_scaling_at(float(tk)) for tk in t])
    model = true_model if true_model is not None else getattr(plant, "model", None)
    A = np.asarray(plant.input_scaling, float)
    if model is not None:
        P = np.asarray(model.parameters, float)
        target = P * model.block_scaling(controller.A_hat / A)
        names = tuple(model.parameter_names)
        sizes = tuple(blk.stop - blk.start for blk in model.blocks)
    else:
        P = np.full(controller.n_parameters, np.nan)
        target = P
        names = tuple(f"p{j + 1}" for j in range(controller.n_parameters))
        sizes = tuple(blk.stop - blk.start for blk in controller.model.blocks)
    return Result(
        t=t, q=q, qd=qd, q_d=ref[0], qd_d=ref[1], qdd_d=ref[2], e=e, r=r, tau=tau,
        P_hat=X[:, controller.slice_P_hat], z=X[:, controller.slice_z], V=V,
        parameter_names=names, true_parameters=P, target_parameters=target, input_scaling=A,
        input_scaling_estimate=controller.A_hat, controller=controller.describe(),
        scenario=scenario, solver=dict(solver or {}), extra=extra, version=version,
        block_sizes=sizes,
    )
