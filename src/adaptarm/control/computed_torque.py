"""Computed torque with a guessed actuator scaling, Eq. (14) (no stability proof if A_hat != A)."""

from __future__ import annotations

import numpy as np

from ..models.base import RobotModel
from . import kernels as kn
from .base import Controller, Reference, scenario_names
from .filters import ErrorFilter
from .gains import finite_vector, gain_matrix


class ComputedTorqueController(Controller):
    r"""Computed torque with A_hat, Eq. (14).

    .. math:: \tau = \hat A^{-1}\left[D(q)(\ddot q_d + K_v \dot e + K_p e) + C(q, \dot q)\dot q
              + G(q)\right]

    evaluated with a model parameter vector (default: the model's true P) through the regressor,
    since Psi(q, q', q', a) P = D a + C q' + G.

    The state layout is the common one, with P_hat held at ``model_parameters`` and z the
    integral of r (computed for reporting; the law does not use it).

    Parameters
    ----------
    model : RobotModel
    A_hat : array_like
        Fixed diagonal guess of A.
    Kp, Kv : array_like
        Symmetric positive definite (n, n) position and velocity gains.
    model_parameters : array_like, shape (p,), optional
        Parameters used in D, C, G (default ``model.parameters``: exact dynamics but for A).
    filter : ErrorFilter, optional
        Only used to report r.
    """

    law = "computed-torque"

    @scenario_names
    def __init__(
        self,
        model: RobotModel,
        *,
        A_hat=1.0,
        Kp,
        Kv,
        model_parameters=None,
        filter: ErrorFilter | None = None,
    ):
        super().__init__(model, A_hat=A_hat, filter=filter)
        n, p = self.dof, self.n_parameters
        self.Kp = gain_matrix("Kp", Kp, n, definite=True)
        self.Kv = gain_matrix("Kv", Kv, n, definite=True)
        self.P_hat0 = (
            np.array(model.parameters, dtype=float)
            if model_parameters is None
            else finite_vector("model_parameters", model_parameters, p)
        )

    has_kernels = True

    def evaluate(self, t, q, qd, ref: Reference, x):
        # Eqs. (1)-(3) and (14): the kernels of adaptarm.control.kernels, as in every engine
        n, p = self.dof, self.n_parameters
        L = self.arrays()
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        x = np.ascontiguousarray(x, dtype=float)
        e, ed, r, qr_d, qr_dd, a = np.empty((6, n))
        tau = np.empty(n)
        dx = np.empty(self.n_states)
        qdd_d = np.ascontiguousarray(ref.qdd_d, dtype=float)
        kn.filter_signals_jit(
            q,
            qd,
            np.ascontiguousarray(ref.q_d, dtype=float),
            np.ascontiguousarray(ref.qd_d, dtype=float),
            qdd_d,
            x[n + p :],
            L.c,
            L.A_f,
            L.B_f,
            L.C_f,
            e,
            ed,
            r,
            qr_d,
            qr_dd,
            dx[n + p :],
        )
        kn.ct_acceleration_jit(qdd_d, e, ed, L.Kp, L.Kv, a)
        Psi = np.ascontiguousarray(self.model.regressor(q, qd, qd, a), dtype=float)
        ints, F = self.flat_arrays()
        kn.computed_torque_flat(
            Psi, r, x[n : n + p], ints, F, self.filter.order, tau, dx[:n], dx[n : n + p]
        )
        return tau, dx

    def _make_arrays(self) -> kn.LawArrays:
        return self._pack(law=kn.LAW_COMPUTED_TORQUE, Kp=self.Kp, Kv=self.Kv)

    def describe(self) -> dict:
        out = super().describe()
        out.update(Kp=self.Kp.tolist(), Kv=self.Kv.tolist(), model_parameters=self.P_hat0.tolist())
        return out
