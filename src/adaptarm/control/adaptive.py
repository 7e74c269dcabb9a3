"""The paper's adaptive controller with a fixed actuator guess, Eqs. (17), (18), (23)."""

from __future__ import annotations

import numpy as np

from .._checks import limit_vector
from ..errors import ModelError
from ..models.base import RobotModel
from . import kernels as kn
from .base import scenario_names
from .filters import ErrorFilter
from .gains import finite_vector, gain_matrix
from .law import BuiltinLaw


def _check_block_diagonal(Gamma: np.ndarray, blocks) -> None:
    """Theorem 3.1 needs Q = M(A A_hat^-1) Gamma symmetric for the unknown diagonal A, which
    holds for every A only if Gamma does not couple parameters of different rows."""
    for i, bi in enumerate(blocks):
        for j, bj in enumerate(blocks):
            if i != j and (Gamma[bi, bj] != 0).any():
                raise ModelError(
                    f"Gamma (gamma) couples the parameter blocks of rows {i + 1} and {j + 1}; "
                    "Theorem 3.1 needs M(A A_hat^-1) Gamma symmetric for any diagonal A, so "
                    "Gamma must be block-diagonal by rows"
                )


def gamma_matrix(Gamma, p: int) -> np.ndarray:
    """Adaptation gain as a (p, p) symmetric positive definite matrix (scalar, vector or matrix)."""
    return gain_matrix("Gamma (gamma)", Gamma, p, definite=True)


class AdaptiveController(BuiltinLaw):
    r"""Slotine-Li-type adaptive law with fixed A_hat and integral action.

    Output, Eqs. (17)-(18):

    .. math:: \tau = \hat A^{-1}\left[\Psi(q, \dot q, \dot q_r, \ddot q_r)\hat P + K r
              + K_i \int_0^t r\,dt\right]

    Adaptation, Eq. (23): :math:`\dot{\hat P} = \Gamma \Psi^T r`, or its robust modification
    (``robust=``, :mod:`adaptarm.control.robust`).

    With ``adapt=False`` the estimate is frozen at P_hat(0): the paper's non-adaptive control of
    Sec. 4.2 (Gamma = 0).

    Parameters
    ----------
    model : RobotModel
        Gives the regressor Psi (its true parameters are not used).
    A_hat : array_like, shape (n,) or scalar
        Fixed diagonal guess of A, never adapted.
    K : array_like
        Symmetric positive definite (n, n); a vector is a diagonal, a scalar a multiple of I.
    Ki : array_like, default 0
        Symmetric positive semidefinite (n, n); zero turns the integral action off (plain
        Slotine-Li).
    Gamma : array_like
        Symmetric positive definite (p, p) adaptation gain (scalar or per-parameter vector for a
        diagonal). Ignored when ``adapt=False``.
    P_hat0 : array_like, shape (p,)
        Initial estimate P_hat(0) (default zeros).
    filter : ErrorFilter, optional
        H(s) of Eq. (2); default 1/(s + 5).
    adapt : bool, default True
    robust : RobustModification, optional
        A modification of Eq. (23) against parameter drift (:mod:`adaptarm.control.robust`):
        sigma, e-modification, projection onto a box, or a dead zone on r.
    torque_limit : array_like, shape (n,), optional
        The actuators' limits |tau_i| <= torque_limit_i, needed by ``anti_windup``.
    anti_windup : {"none", "conditional"}
        ``"conditional"``: conditional integration (clamping; K. J. Astrom and T. Hagglund,
        Advanced PID Control, ISA, 2006, on integrator windup): z_i' = 0 while the commanded tau_i
        is beyond its limit and K_i r pushes it further out (r_i (K_i)_ii tau_i > 0); otherwise
        z' = r. Needs a diagonal K_i.

    Notes
    -----
    Theorem 3.1 (i) asks A A_hat^-1 K symmetric positive definite and A A_hat^-1 K_i symmetric
    positive semidefinite; for diagonal gains and diagonal A, A_hat > 0 this holds whatever the
    true A. The closed loop is Eq. (19); along it the Lyapunov function of Eq. (A1) satisfies
    V' = -r^T A A_hat^-1 K r (A2)-(A4), and under persistent excitation
    P_hat -> M(A_hat A^-1) P (Eq. 24).
    """

    law = name = "adaptive"
    law_codes = (kn.LAW_ADAPTIVE,)

    @scenario_names
    def __init__(
        self,
        model: RobotModel,
        *,
        A_hat=1.0,
        K,
        Ki=0.0,
        Gamma=1.0,
        P_hat0=None,
        filter: ErrorFilter | None = None,
        adapt: bool = True,
        robust=None,
        torque_limit=None,
        anti_windup: str = "none",
    ):
        super().__init__(model, A_hat=A_hat, filter=filter)
        n, p = self.dof, self.n_parameters
        self.K = gain_matrix("K", K, n, definite=True)
        self.Ki = gain_matrix("Ki", Ki, n, definite=False)
        self.adapt = bool(adapt)
        if self.adapt:
            self.Gamma = gamma_matrix(Gamma, p)
        else:
            self.Gamma = np.zeros((p, p))
        diagonal = _is_diagonal(self.Gamma)
        if self.adapt and not diagonal:  # (a diagonal Gamma couples no blocks)
            _check_block_diagonal(self.Gamma, model.blocks)
        self._gamma_diag = self.Gamma.diagonal().copy() if diagonal else None
        self.P_hat0 = (
            np.zeros(p)
            if P_hat0 is None
            else finite_vector("P_hat0 (initial_parameters)", P_hat0, p)
        )
        if not self.adapt:
            self.law = "non-adaptive"
        if robust is not None:
            if not self.adapt:
                raise ModelError("robust adaptation needs adaptation on (law 'adaptive')")
            if getattr(robust, "code", None) is None:
                raise ModelError(f"robust modification {type(robust).__name__} has no kernel")
            robust.check(p, self.P_hat0, self.Gamma)
            if getattr(robust, "width", None) is not None and robust.width.shape != (n,):
                raise ModelError(f"robust width must have {n} entries")
        self.robust = robust
        self.torque_limit = (
            None if torque_limit is None else limit_vector("torque_limit", torque_limit, n)
        )
        if anti_windup not in ("none", "conditional"):
            raise ModelError(f"anti_windup must be 'none' or 'conditional', got {anti_windup!r}")
        if anti_windup != "none":
            if self.torque_limit is None:
                raise ModelError("anti_windup needs the torque limit (plant torque_limit)")
            if not _is_diagonal(self.Ki):
                raise ModelError("anti_windup 'conditional' needs a diagonal Ki")
        self.anti_windup = anti_windup
        self._ki_diag = self.Ki.diagonal().copy()

    has_kernels = True

    @staticmethod
    def output_rate(Psi, r, z, P_hat, C, tau, dz, dP_hat):  # pragma: no cover - compiled
        """tau of Eqs. (17)-(18), z' = r (or conditional integration) and P_hat' of Eq. (23)
        with the law's robust modification (:func:`adaptarm.control.kernels.adaptive_law`),
        with g_x = 0: the work's g_x slot, which only the prediction-error laws ever write."""
        n = Psi.shape[0]
        p = Psi.shape[1]
        og = kn.work_offsets_jit(n, p)[3]
        kn.adaptive_law_jit(
            Psi,
            r,
            z,
            P_hat,
            C.A_hat_inv,
            C.K,
            C.Ki,
            C.gamma_mode,
            C.Gamma,
            C.robust,
            C.robust_gain,
            C.P_hat0,
            C.lower,
            C.upper,
            C.eps,
            C.width,
            C.windup,
            C.torque_limit,
            C.work[og : og + p],
            tau,
            dz,
            dP_hat,
        )

    @property
    def gamma_mode(self) -> int:
        """How Eq. (23) reads Gamma: 0 adaptation off, 1 diagonal, 2 full (see ``kernels``)."""
        if not self.adapt:
            return kn.GAMMA_FROZEN
        return kn.GAMMA_DIAGONAL if self._gamma_diag is not None else kn.GAMMA_FULL

    def _make_arrays(self) -> kn.LawArrays:
        p = self.n_parameters
        fields = dict(
            law=kn.LAW_ADAPTIVE,
            K=self.K,
            Ki=self.Ki,
            gamma_mode=self.gamma_mode,
            Gamma=self.Gamma,
            P_hat0=self.P_hat0,
        )
        if self.robust is not None:
            fields.update(self.robust.arrays(self.dof, p))
        if self.anti_windup == "conditional":
            fields.update(windup=kn.WINDUP_CONDITIONAL, torque_limit=self.torque_limit)
        return self._pack(**fields)

    def post_update(self, x: np.ndarray) -> None:
        """After a discrete-time update of the state: clip P_hat to the robust box (kernel
        :func:`adaptarm.control.kernels.post_update`)."""
        if self.robust is not None:
            L = self.arrays()
            kn.post_update_jit(x[self.slice_P_hat], L.robust, L.lower, L.upper)

    def lyapunov_weights(self, model: RobotModel, A):
        """(LKi, ML, Q_inv) of V, Eq. (A1): A A_hat^-1 Ki, the diagonal of M(A A_hat^-1) and
        (M(A A_hat^-1) Gamma)^-1; None without adaptation, or where A A_hat^-1 Ki or
        M(A A_hat^-1) Gamma is not symmetric (outside Theorem 3.1 (i): V is undefined)."""
        if not self.adapt:
            return None
        L = np.asarray(A, float) * self.A_hat_inv
        LKi = L[:, None] * self.Ki
        ML = np.ascontiguousarray(model.block_scaling(L), dtype=float)
        if not _symmetric(LKi):
            return None
        gd = self._gamma_diag
        if gd is not None:  # a diagonal Gamma (the paper's): Q diagonal, its inverse 1 / q_jj
            q = ML * gd
            if 0.0 not in q.tolist():  # (every entry nonzero: NaN counts as nonzero)
                Q_inv = np.zeros((q.size, q.size))
                Q_inv.flat[:: q.size + 1] = 1.0 / q
                return np.ascontiguousarray(LKi), ML, Q_inv
        Q = ML[:, None] * self.Gamma
        if not _symmetric(Q):
            return None
        return np.ascontiguousarray(LKi), ML, np.ascontiguousarray(np.linalg.inv(Q))

    def describe(self) -> dict:
        out = super().describe()
        if self.robust is not None:
            out["robust"] = self.robust.describe()
        if self.anti_windup != "none":
            out["anti_windup"] = self.anti_windup
        out.update(
            K=self.K.tolist(),
            Ki=self.Ki.tolist(),
            Gamma=(
                self._gamma_diag.tolist() if self._gamma_diag is not None else self.Gamma.tolist()
            ),
            P_hat0=self.P_hat0.tolist(),
        )
        return out


def _symmetric(M: np.ndarray) -> bool:
    """M = M^T to rounding (exactly, as for diagonal gains, checked first: a small matrix by
    its entries as Python floats, without NumPy's reduction machinery)."""
    exact = M.tolist() == M.T.tolist() if M.size <= 64 else bool((M == M.T).all())
    return exact or bool(np.allclose(M, M.T, rtol=1e-12, atol=1e-14))


def _is_diagonal(M: np.ndarray) -> bool:
    # every nonzero entry on the diagonal (NaN counts as nonzero)
    return bool(np.count_nonzero(M) == np.count_nonzero(M.diagonal()))


def non_adaptive(model: RobotModel, **kwargs) -> AdaptiveController:
    """The paper's non-adaptive control (Sec. 4.2): Eq. (17) with P_hat frozen at P_hat(0)."""
    kwargs.pop("Gamma", None)
    return AdaptiveController(model, adapt=False, **kwargs)


__all__ = ["AdaptiveController", "non_adaptive", "gamma_matrix", "ModelError"]
