"""Computed torque with a guessed actuator scaling, Eq. (14) (no stability proof if A_hat != A)."""

from __future__ import annotations

import numpy as np

from ..models.base import RobotModel
from . import kernels as kn
from .base import scenario_names
from .filters import ErrorFilter
from .gains import finite_vector, gain_matrix
from .law import BuiltinLaw


class ComputedTorqueController(BuiltinLaw):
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

    law = name = "computed-torque"
    law_codes = (kn.LAW_COMPUTED_TORQUE,)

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

    @staticmethod
    def regressor_point(qd, e, ed, qdd_d, C, a):  # pragma: no cover - compiled
        """Psi(q, q', q', a) with a = q_d'' + K_v e' + K_p e, the acceleration of Eq. (14)."""
        kn.ct_acceleration_jit(qdd_d, e, ed, C.Kp, C.Kv, a)
        return qd, qd, a

    @staticmethod
    def output_rate(Psi, r, P_hat, C, tau, dz, dP_hat):  # pragma: no cover - compiled
        """tau of Eq. (14), A_hat^-1 Psi(q, q', q', a) P (:func:`~adaptarm.control.kernels.
        computed_torque`); nothing integrates."""
        kn.computed_torque_jit(Psi, r, P_hat, C.A_hat_inv, tau, dz, dP_hat)

    def _make_arrays(self) -> kn.LawArrays:
        return self._pack(law=kn.LAW_COMPUTED_TORQUE, Kp=self.Kp, Kv=self.Kv)

    def describe(self) -> dict:
        out = super().describe()
        out.update(Kp=self.Kp.tolist(), Kv=self.Kv.tolist(), model_parameters=self.P_hat0.tolist())
        return out
