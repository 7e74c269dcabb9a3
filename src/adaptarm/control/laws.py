r"""The laws a researcher compares the paper's against, on the same controller interface.

Each law here is a :class:`~adaptarm.control.base.Controller` whose equations are kernels of
:mod:`adaptarm.control.kernels` (``law.arrays()`` packs them), so it runs in every engine: the
continuous and sampled Python loops, the compiled loop, the batch runner and
:class:`adaptarm.realtime.Controller`. Scenario names (``[controller] law = ...``):

================================  ============================================================
``pd-gravity``                    :class:`PDGravityController` (Takegaki & Arimoto 1981)
``slotine-li``                    :class:`SlotineLiController` (Slotine & Li 1987)
``composite``                     :class:`CompositeController` (Slotine & Li 1989)
``concurrent-learning``           :class:`ConcurrentLearningController` (Chowdhary & Johnson
                                  2010, 2011)
================================  ============================================================

The prediction-error laws (composite, concurrent learning) use the filtered dynamics of
:func:`adaptarm.control.kernels.prediction_terms`: with f = lam_f / (s + lam_f),

.. math:: W = f * \Psi(q, \dot q, \dot q, \ddot q) = \lambda_f M(q, \dot q) + S,\quad
          \dot S = \lambda_f (B - \lambda_f M - S),\quad
          \tau_f = f * \tau,

from the momentum form D q'' = d/dt(D q') - D'(q, q') q' (M P = D(q) q', B = Psi(q, q', q', 0)
- N, N P = D' q'): q'' is never needed. Row i of Eq. (4), filtered, reads a_i tau_f,i = W_i P,
so the prediction error eps = W P_hat - A_hat tau_f vanishes at P_hat = M(A_hat A^-1) P, the
point of Eq. (24). N, the derivative of the model's own D along q', is a five-point central
difference of the model's regressor kernel (steps up to 2e-3 rad, error about 1e-13 relative;
no measured signal is differentiated). Each row's prediction error is normalised by
1 + |W_i|^2. The identity is exact for a start at rest (q'(0) = 0) and a plant that applies
A tau (no torque saturation, disturbance or unmodelled friction).
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..models.base import RobotModel
from . import kernels as kn
from .adaptive import AdaptiveController
from .base import Controller, scenario_names
from .filters import ErrorFilter
from .gains import finite_vector, gain_matrix
from .law import BuiltinLaw

LAW_NAMES = ("pd-gravity", "slotine-li", "composite", "concurrent-learning")
#: concurrent learning counts a row as identified once the rate at which its stack alone pulls
#: the row's estimate error down, integrated over time, reaches this: a bound shrunk by
#: e^4 = 55 (2 %)
CL_CLAIM = 4.0


#: the least-squares gain counts a row as identified once Gamma(t) has shrunk to this share of
#: Gamma(0) in every direction of the row's block
LS_RESIDUAL = 0.1


class PDGravityController(BuiltinLaw):
    r"""PD control plus gravity compensation with the nominal model and A_hat.

    .. math:: \tau = \hat A^{-1}\left[G_{nom}(q) + K_p e + K_v \dot e\right],\quad
              G_{nom}(q) = \Psi(q, 0, 0, 0) P_{nom}

    (e = q_d - q, Eq. 1). Source: M. Takegaki and S. Arimoto, "A new feedback method for
    dynamic control of manipulators", ASME J. Dyn. Syst. Meas. Control 103(2), 1981: for a
    set point and exact gravity the closed loop is globally asymptotically stable
    (V = 1/2 q'^T D q' + 1/2 e^T K_p e). There is no adaptation; with A_hat != A the arm
    settles where A A_hat^-1 [G_nom(q) + K_p e] = G(q), at the steady error
    e = K_p^-1 [A_hat A^-1 G(q) - G_nom(q)], q = q_d - e (solved as a fixed point). V of
    Eq. (A1) is not this law's: the Result carries none.

    Parameters
    ----------
    model : RobotModel
    A_hat : array_like
        Fixed diagonal guess of A.
    Kp, Kv : array_like
        Symmetric positive definite (n, n) gains (vector: diagonal).
    model_parameters : array_like, shape (p,), optional
        The nominal P_nom of G_nom (default the model's P: exact gravity, but for A).
    filter : ErrorFilter, optional
        Only used to report r.
    """

    law = name = "pd-gravity"
    has_kernels = True
    law_codes = (kn.LAW_PD_GRAVITY,)
    #: G_nom(q) = Psi(q, 0, 0, 0) P_nom
    regressor_at = ("zeros", "zeros", "zeros")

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

    @staticmethod
    def output_rate(Psi, e, ed, r, P_hat, C, tau, dz, dP_hat):  # pragma: no cover - compiled
        """tau = A_hat^-1 [G_nom(q) + K_p e + K_v e'] (:func:`~adaptarm.control.kernels.
        pd_gravity`); nothing integrates."""
        kn.pd_gravity_jit(Psi, e, ed, r, P_hat, C.A_hat_inv, C.Kp, C.Kv, tau, dz, dP_hat)

    def _make_arrays(self) -> kn.LawArrays:
        return self._pack(law=kn.LAW_PD_GRAVITY, Kp=self.Kp, Kv=self.Kv)

    def steady_error(self, q_d, model: RobotModel, A, *, iterations: int = 200) -> np.ndarray:
        """The error e at which the arm rests at the set point q_d with the true ``model``
        and A: e = K_p^-1 [A_hat A^-1 G(q_d - e) - G_nom(q_d - e)] (fixed-point iteration)."""
        q_d = np.asarray(q_d, float)
        A = np.asarray(A, float) * np.ones(self.dof)
        z0 = np.zeros(self.dof)
        e = np.zeros(self.dof)
        for _ in range(iterations):
            q = q_d - e
            g_nom = self.model.regressor(q, z0, z0, z0) @ self.P_hat0
            e = np.linalg.solve(self.Kp, self.A_hat / A * model.gravity(q) - g_nom)
        return e

    def describe(self) -> dict:
        out = super().describe()
        out.update(Kp=self.Kp.tolist(), Kv=self.Kv.tolist(), model_parameters=self.P_hat0.tolist())
        return out


# ----------------------------------------------------------------------------- Slotine-Li
def ordinary_parameter_map(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(T, theta): the map P = T theta from the model's ordinary parameter vector theta (each
    physical parameter once, or a URDF robot's 10 inertial parameters per body) to its
    row-decoupled P, and the true theta; Psi T is the ordinary regressor Y of Slotine & Li.

    URDF robots (``full_regressor``): T solves Psi T = Y_full over random states. Other
    models: the copies of one physical parameter (``shared_parameters``, and labels
    ``row<i>_<name>`` of the planar chain) form one column. Raises ModelError when the true P
    is not T theta for any theta (the model gives no ordinary parameter vector).
    """
    hit = _MAPS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1], hit[2]
    T, theta = _ordinary_parameter_map(model)
    T.setflags(write=False)
    theta.setflags(write=False)
    if len(_MAPS) >= 16:
        _MAPS.pop(next(iter(_MAPS)))
    _MAPS[id(model)] = (model, T, theta)
    return T, theta


#: recent maps by model (a URDF robot's takes seconds), holding the model itself
_MAPS: dict[int, tuple] = {}


def _ordinary_parameter_map(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    P = np.asarray(model.parameters, float)
    p = P.size
    T = None
    if hasattr(model, "full_regressor") and hasattr(model, "inertial_parameters"):
        rng = np.random.default_rng(12345)
        theta = np.asarray(model.inertial_parameters, float)
        n = model.dof
        k = max(4, 3 * theta.size // n + 2)
        Ps, Ys = [], []
        for _ in range(k):
            q, qd, a, b = rng.uniform(-1.5, 1.5, (4, n))
            Ps.append(model.regressor(q, qd, a, b))
            Ys.append(model.full_regressor(q, qd, a, b))
        Psi_all, Y_all = np.vstack(Ps), np.vstack(Ys)
        Tn = np.linalg.lstsq(Psi_all, Y_all, rcond=None)[0]
        if np.allclose(
            Psi_all @ Tn, Y_all, rtol=0, atol=1e-8 * max(1.0, np.abs(Y_all).max())
        ) and np.allclose(Tn @ theta, P, rtol=1e-8, atol=1e-10):
            Tn[np.abs(Tn) < 1e-12] = 0.0
            return Tn, theta.copy()
    parent = list(range(p))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for group in model.shared_parameters:
        for j in group[1:]:
            parent[find(j)] = find(group[0])
    by_label: dict[str, int] = {}
    for j, name in enumerate(model.parameter_names):
        if name.startswith("row") and "_" in name:
            label = name.split("_", 1)[1]
            if label in by_label:
                parent[find(j)] = find(by_label[label])
            else:
                by_label[label] = j
    roots = sorted({find(j) for j in range(p)})
    T = np.zeros((p, len(roots)))
    for c, root in enumerate(roots):
        for j in range(p):
            if find(j) == root:
                T[j, c] = 1.0
    theta = np.linalg.lstsq(T, P, rcond=None)[0]
    if not np.allclose(T @ theta, P, rtol=1e-9, atol=1e-12):
        raise ModelError(
            f"slotine-li: model {model.name!r} gives no ordinary parameter vector "
            "(its row-decoupled copies disagree)"
        )
    return T, theta


class SlotineLiController(AdaptiveController):
    r"""The standard Slotine-Li adaptive law in the ordinary parameters, with A assumed I.

    .. math:: \tau = Y(q, \dot q, \dot q_r, \ddot q_r)\hat\theta + K r,\quad
              \dot{\hat\theta} = \Gamma_o Y^T r

    (r = e' + lambda e, so the sign is that of Slotine & Li's -Gamma Y^T s with s = -r). Source:
    J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", Int. J.
    Robotics Research 6(3), 1987. Y = Psi T is the ordinary regressor and theta the ordinary
    parameter vector (:func:`ordinary_parameter_map`: each physical parameter once, not once
    per row). The state keeps P_hat = T theta_hat, the same estimate in the row-decoupled
    layout (so results compare with the other laws); in those coordinates the law is the
    kernel of Eq. (23) with the row-coupled gain Gamma = T Gamma_o T^T, A_hat = I and Ki = 0.

    Guarantee: with A = a I (a > 0) the closed loop is D r' + C r + a K r = Y (theta - a
    theta_hat) and V = 1/2 r^T D r + 1/(2a) eta^T Gamma_o^-1 eta, eta = theta - a theta_hat,
    gives V' = -a r^T K r <= 0; theta_hat -> theta / a under persistent excitation. When A is not
    a multiple of I, A Y theta_hat is not Y of any parameter vector (the rows share theta):
    no V exists (the Result has none) and the estimate has no fixed point to converge to.

    Parameters
    ----------
    model : RobotModel
    K : array_like
        Symmetric positive definite (n, n).
    Gamma : array_like
        Gamma_o, symmetric positive definite over theta (scalar, vector of len(theta), matrix).
    P_hat0 : array_like, optional
        theta_hat(0) (len(theta)), or a row-decoupled P_hat(0) whose copies agree; default 0.
    filter : ErrorFilter, optional
    robust : RobustModification, optional
        sigma, e-modification or dead zone (a box projection acts on the row-decoupled copies
        and would break P_hat = T theta_hat: refused). The leakage of sigma and e-modification
        acts on the row-decoupled copies too: in the ordinary parameters it is
        theta_hat' = Gamma_o [Y^T r - s T^T T (theta_hat - theta_hat0)], so a parameter held by
        k rows leaks at k times sigma (T^T T counts the copies); the textbook law has
        s (theta_hat - theta_hat0).
    """

    law = name = "slotine-li"
    has_kernels = True

    @scenario_names
    def __init__(
        self,
        model: RobotModel,
        *,
        K,
        Gamma=1.0,
        P_hat0=None,
        filter: ErrorFilter | None = None,
        robust=None,
    ):
        Controller.__init__(self, model, A_hat=1.0, filter=filter)
        n, p = self.dof, self.n_parameters
        T, theta = ordinary_parameter_map(model)
        self.T = T
        self.T_pinv = np.linalg.pinv(T)
        self.theta_true = theta
        po = T.shape[1]
        self.K = gain_matrix("K", K, n, definite=True)
        self.Ki = np.zeros((n, n))
        self._ki_diag = np.zeros(n)
        self.adapt = True
        self.Gamma_o = gain_matrix("Gamma (gamma)", Gamma, po, definite=True)
        self.Gamma = T @ self.Gamma_o @ T.T
        self._gamma_diag = None
        if P_hat0 is None:
            th0 = np.zeros(po)
        else:
            v = np.asarray(P_hat0, dtype=float).reshape(-1)
            if v.size == po:
                th0 = finite_vector("P_hat0 (initial_parameters)", v, po)
            elif v.size == p:
                v = finite_vector("P_hat0 (initial_parameters)", v, p)
                th0 = self.T_pinv @ v
                if not np.allclose(T @ th0, v, rtol=1e-9, atol=1e-12):
                    raise ModelError(
                        "P_hat0 (initial_parameters) must give every copy of a "
                        "physical parameter one value for law 'slotine-li'"
                    )
            else:
                raise ModelError(
                    f"P_hat0 (initial_parameters) must have {po} (ordinary) or {p} "
                    f"entries, got {v.size}"
                )
        self.theta0 = th0
        self.P_hat0 = T @ th0
        if robust is not None:
            if getattr(robust, "kind", None) == "projection":
                raise ModelError(
                    "robust projection acts on the row-decoupled copies: not for law 'slotine-li'"
                )
            robust.check(p, self.P_hat0, self.Gamma)
            if getattr(robust, "width", None) is not None and robust.width.shape != (n,):
                raise ModelError(f"robust width must have {n} entries")
        self.robust = robust
        self.torque_limit = None
        self.anti_windup = "none"

    def theta_hat(self, P_hat) -> np.ndarray:
        """theta_hat = T^+ P_hat (rows: time) from the row-decoupled estimate."""
        return np.asarray(P_hat, float) @ self.T_pinv.T

    def lyapunov_weights(self, model: RobotModel, A):
        """(LKi, ML, Q_inv) of V = 1/2 r^T D r + 1/(2a) eta^T Gamma_o^-1 eta, eta = theta -
        a theta_hat = T^+ (P - a P_hat), where A = a I; None otherwise (no V exists) or where
        the true P is not T theta."""
        A = np.asarray(A, float) * np.ones(self.dof)
        if not np.allclose(A, A[0], rtol=1e-12, atol=0.0):
            return None
        P = np.asarray(model.parameters, float)
        if P.size != self.n_parameters or not np.allclose(
            self.T @ (self.T_pinv @ P), P, rtol=1e-9, atol=1e-12
        ):
            return None
        a = float(A[0])
        Tp = self.T_pinv
        Q_inv = Tp.T @ np.linalg.inv(self.Gamma_o) @ Tp / a
        n, p = self.dof, self.n_parameters
        return (np.zeros((n, n)), np.full(p, a), np.ascontiguousarray(Q_inv))

    def describe(self) -> dict:
        out = Controller.describe(self)
        if self.robust is not None:
            out["robust"] = self.robust.describe()
        out.update(
            K=self.K.tolist(),
            Gamma=self.Gamma_o.tolist(),
            theta_hat0=self.theta0.tolist(),
            P_hat0=self.P_hat0.tolist(),
        )
        return out


# ------------------------------------------------------------------ prediction-error laws
class _PredictionErrorController(AdaptiveController):
    """Common part of composite adaptation and concurrent learning: the row-decoupled gradient
    law of Eqs. (17), (18), (23) (every robust option) plus a prediction-error term over the
    filtered dynamics (module docstring; kernel :func:`adaptarm.control.kernels.prediction_law`)."""

    _code = kn.LAW_COMPOSITE
    #: the law's own states after the filter's (filtered regressor, torque, and the gain or
    #: stack of each law), sized by its settings
    parts = {"xl": ...}
    #: the eleven regressor evaluations of :func:`adaptarm.control.kernels.prediction_terms`
    probes = kn.N_EVALUATIONS

    @staticmethod
    def probe_points(q, qd, points):  # pragma: no cover - compiled
        """The eleven evaluations' points (:func:`~adaptarm.control.kernels.momentum_probes`);
        returns the probe step."""
        return kn.momentum_probes_jit(q, qd, points)

    @staticmethod
    def probe_storage(C):  # pragma: no cover - compiled
        """The points and the evaluations in the work of the law's constants, where
        :func:`~adaptarm.control.kernels.prediction_terms` reads the evaluations."""
        n = C.A_hat_inv.shape[0]
        p = C.P_hat0.shape[0]
        o = kn.work_offsets_jit(n, p)[4]
        points = C.work[o : o + 4 * kn.N_EVALUATIONS * n].reshape((kn.N_EVALUATIONS, 4, n))
        values = C.work[: kn.N_EVALUATIONS * n * p].reshape((kn.N_EVALUATIONS, n, p))
        return points, values

    @staticmethod
    def output_rate(Psi, r, z, P_hat, xl, C, tau, dz, dP_hat, dxl, probe_step):  # pragma: no cover
        """Composite adaptation or concurrent learning after their regressor evaluations
        (:func:`~adaptarm.control.kernels.prediction_law`)."""
        kn.prediction_law_jit(Psi, r, z, P_hat, xl, dxl, probe_step, C, tau, dz, dP_hat)

    @scenario_names
    def __init__(self, model: RobotModel, *, lam_f=10.0, kappa=1.0, **kwargs):
        super().__init__(model, **kwargs)
        self.lam_f = float(lam_f)
        self.kappa = float(kappa)
        if not (np.isfinite(self.lam_f) and self.lam_f > 0):
            raise ModelError(f"prediction_filter must be a positive rate (1/s), got {lam_f!r}")
        if not (np.isfinite(self.kappa) and self.kappa > 0):
            raise ModelError(f"prediction_gain must be positive, got {kappa!r}")
        if self.anti_windup != "none":
            raise ModelError(
                f"anti_windup is not for law {self.law!r}: its prediction error "
                "needs the commanded torque applied"
            )

    def _law_fields(self) -> dict:
        return {}

    def _make_arrays(self) -> kn.LawArrays:
        base = super()._make_arrays()
        fields = dict(base._asdict())
        fields.update(law=self._code, lam_f=self.lam_f, kappa=self.kappa, **self._law_fields())
        return self._pack(**fields)

    def filtered_pairs(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(S, tau_f) of the state(s) x: S (..., n, p) and tau_f (..., n)."""
        n, p = self.dof, self.n_parameters
        xl = np.asarray(x, float)[..., self.slice_law]
        return xl[..., : n * p].reshape(xl.shape[:-1] + (n, p)), xl[..., n * p : n * p + n]

    def describe(self) -> dict:
        out = super().describe()
        out.update(prediction_filter=self.lam_f, prediction_gain=self.kappa)
        return out


class CompositeController(_PredictionErrorController):
    r"""Composite adaptation: tracking error plus torque-prediction error, row-decoupled.

    .. math:: \tau = \hat A^{-1}[\Psi\hat P + K r + K_i z],\quad
              \dot{\hat P} = \Gamma\left[\Psi^T r - \kappa W^T \nu\varepsilon\right],\quad
              \varepsilon = W\hat P - \hat A\tau_f

    with the filtered regressor W and torque tau_f of the module docstring and the
    normalisation nu = diag(1 / (1 + |W_i|^2)); optionally the least-squares gain
    :math:`\dot\Gamma = -\kappa\Gamma W^T\nu W\Gamma` (``least_squares``;
    Gamma(0) the given Gamma, block-diagonal by rows for all t because W^T W is). Source:
    J.-J. E. Slotine and W. Li, "Composite adaptive control of robot manipulators",
    Automatica 25(4), 1989, here in the paper's row-decoupled parameters: since
    a_i tau_f,i = W_i P, eps = -W M(A A_hat^-1)^-1 eta and, with L = A A_hat^-1,

        V = V(A1),  V' = -r^T L K r - kappa eps^T L nu eps <= 0        (constant Gamma)
        V_LS' = -r^T L K r - kappa/2 eps^T L nu eps   (V with Gamma(t) in Q)

    so P_hat -> M(A_hat A^-1) P (Eq. 24) as soon as the stacked W of each row has been
    exciting, and stays there at rest. V is in the Result for constant Gamma; with the
    least-squares gain its weight Q(t) is a state and the Result carries no V.

    Parameters
    ----------
    least_squares : bool
        The least-squares gain (covariance in the controller state: each row's block of
        Gamma(t) only, sum of m_i^2 entries; :meth:`gain` assembles the (p, p) matrix).
    lam_f : float
        Rate of the prediction filter lam_f / (s + lam_f), 1/s (``prediction_filter``).
    kappa : float
        Weight of the prediction error (``prediction_gain``).
    **kwargs
        As :class:`AdaptiveController` (A_hat, K, Ki, Gamma, P_hat0, filter, robust).
    """

    law = name = "composite"
    has_kernels = True
    _code = kn.LAW_COMPOSITE
    law_codes = (kn.LAW_COMPOSITE,)

    @scenario_names
    def __init__(
        self, model: RobotModel, *, least_squares: bool = False, lam_f=10.0, kappa=1.0, **kwargs
    ):
        super().__init__(model, lam_f=lam_f, kappa=kappa, **kwargs)
        self.least_squares = bool(least_squares)
        if self.least_squares and self.robust is not None and self.robust.kind == "projection":
            raise ModelError(
                "robust projection needs a constant diagonal Gamma: not with the least-squares gain"
            )
        n, p = self.dof, self.n_parameters
        sizes = [b.stop - b.start for b in model.blocks]
        self._law_states(kn.composite_state_size(n, p, self.least_squares, sizes))
        # with the least-squares gain, where each row's block of Gamma(t) sits in x:
        # (the block's slice of P, the slice of x holding it row-major); Gamma(t) stays
        # block-diagonal by rows (W^T nu W is), so nothing else of it is stored
        self._gain_blocks: tuple[tuple[slice, slice], ...] = ()
        if self.least_squares:
            o = self.slice_law.start + n * p + n
            blocks = []
            for b, m in zip(model.blocks, sizes, strict=True):
                blocks.append((b, slice(o, o + m * m)))
                o += m * m
            self._gain_blocks = tuple(blocks)

    def _law_fields(self) -> dict:
        return {"ls": int(self.least_squares)}

    @property
    def slice_gain(self) -> slice:
        """The slice of x holding Gamma(t) with the least-squares gain (each row's
        (m_i, m_i) block, row-major, rows in order; empty without it)."""
        if not self._gain_blocks:
            return slice(self.slice_law.stop, self.slice_law.stop)
        return slice(self._gain_blocks[0][1].start, self._gain_blocks[-1][1].stop)

    def gain_state(self, Gamma) -> np.ndarray:
        """The entries of x (:attr:`slice_gain`) that hold a block-diagonal (p, p) Gamma(t):
        each row's block, row-major. Raises ModelError if ``Gamma`` couples rows."""
        p = self.n_parameters
        G = np.asarray(Gamma, float)
        if G.shape != (p, p):
            raise ModelError(f"Gamma(t) must be ({p}, {p}), got {G.shape}")
        off = G.copy()
        for b, _ in self._gain_blocks:
            off[b, b] = 0.0
        if off.any():
            raise ModelError(
                "Gamma(t) of the least-squares gain is block-diagonal by rows: "
                "this one couples rows"
            )
        parts = [G[b, b].ravel() for b, _ in self._gain_blocks]
        return np.concatenate(parts) if parts else np.zeros(0)

    def gain_blocks(self, x) -> list[np.ndarray]:
        """Each row's block of Gamma(t) of the state(s) x, (..., m_i, m_i) (views of x for an
        array x; the constant Gamma's blocks without the least-squares gain)."""
        if not self.least_squares:
            return [self.Gamma[b, b] for b in self.model.blocks]
        xa = np.asarray(x, float)
        return [
            xa[..., sl].reshape(xa.shape[:-1] + (b.stop - b.start,) * 2)
            for b, sl in self._gain_blocks
        ]

    def initial_state(self) -> np.ndarray:
        x = super().initial_state()
        if self.least_squares:
            x[self.slice_gain] = self.gain_state(self.Gamma)
        return x

    def gain(self, x) -> np.ndarray:
        """Gamma(t) of the state(s) x, (..., p, p): the rows' blocks, zero elsewhere (the
        constant Gamma without the least-squares gain)."""
        if not self.least_squares:
            return self.Gamma
        p = self.n_parameters
        xa = np.asarray(x, float)
        G = np.zeros(xa.shape[:-1] + (p, p))
        for (b, _), blk in zip(self._gain_blocks, self.gain_blocks(xa), strict=True):
            G[..., b, b] = blk
        return G

    def result_extra(self, X, t=None) -> dict:
        """With the least-squares gain, what the law claims to have identified: per row
        ``identification`` = 1 - lambda_max(Gamma(0)^-1 Gamma(t)) over the row's block, the
        share of the prior uncertainty removed in the least informed direction (for pure
        least squares the estimate error is Gamma(t) Gamma(0)^-1 times its initial value), and
        ``identified`` where at most :data:`LS_RESIDUAL` of it is left (Result.extra, (N, n))."""
        if not self.least_squares:
            return {}
        X = np.asarray(X, float)
        out = np.empty((X.shape[0], self.dof))
        for i, (b, G) in enumerate(zip(self.model.blocks, self.gain_blocks(X), strict=True)):
            # with Gamma(0) = L L^T, Gamma(0)^-1 Gamma(t) has the eigenvalues of the symmetric
            # L^-1 Gamma(t) L^-T: one symmetric eigenvalue search per output point
            L_inv = np.linalg.inv(np.linalg.cholesky(self.Gamma[b, b]))
            out[:, i] = 1.0 - np.linalg.eigvalsh(L_inv @ G @ L_inv.T)[:, -1]
        return {"identification": out, "identified": out >= 1.0 - LS_RESIDUAL}

    def lyapunov_weights(self, model: RobotModel, A):
        """V of Eq. (A1) for constant Gamma; None with the least-squares gain."""
        if self.least_squares:
            return None
        return super().lyapunov_weights(model, A)

    def describe(self) -> dict:
        out = super().describe()
        out["least_squares"] = self.least_squares
        return out


#: the most slots per row a stack may have: the state (and every output sample of it) grows
#: with the stack, and the recording rule's search with its square; a stack of full rank
#: needs only the row's block
MAX_STACK_SIZE = 1000


def default_stack_size(model: RobotModel) -> int:
    """Slots per row by default: twice the largest row block, at most 20 more than it."""
    m = max(b.stop - b.start for b in model.blocks)
    return min(2 * m, m + 20)


class ConcurrentLearningController(_PredictionErrorController):
    r"""Concurrent learning: gradient adaptation plus a recorded history stack.

    .. math:: \dot{\hat P} = \Gamma\left[\Psi^T r - \kappa\sum_{k}
              \nu_k W_k^T (W_k\hat P - \hat A\tau_{f,k})\right],\quad
              \nu_k = 1 / (1 + |W_k|^2)

    over the pairs (W_k, A_hat tau_f,k) of the filtered regressor and torque (module docstring)
    recorded per row in a stack of ``stack_size`` slots by the rule of
    :func:`adaptarm.control.kernels.record_stack` (a new point when it differs from the last
    one by ``record_tol`` relative; when full, the replacement that most raises the smallest
    eigenvalue of the row's stacked information). Source: G. Chowdhary and E. Johnson,
    "Concurrent learning for convergence in adaptive control without persistency of
    excitation", IEEE CDC 2010, and "A singular value maximizing data recording algorithm for
    concurrent learning", ACC 2011. Each recorded pair satisfies W_k P = A A_hat^-1 (A_hat tau_f,k)
    row by row, so with L = A A_hat^-1, V of Eq. (A1) gives
    V' = -r^T L K r - kappa sum_k nu_k eps_k^T L eps_k <= 0 between recordings (V does not depend on
    the stack), and once each row's stack has full rank P_hat -> M(A_hat A^-1) P exponentially,
    without persistent excitation.

    The recording is a sample-time event that updates the state in place: the law runs in the
    sampled engines (Python and compiled), the batch and the real-time controller, not in the
    continuous-time engine (:attr:`sampled_only`).

    Parameters
    ----------
    stack_size : int, optional
        Slots per row (>= the largest row block for full rank, at most
        :data:`MAX_STACK_SIZE`; default :func:`default_stack_size`).
    record_tol : float
        Novelty threshold, relative (> 0).
    lam_f : float
        Rate of the prediction filter, 1/s (``prediction_filter``).
    kappa : float
        Weight of the recorded prediction errors (``prediction_gain``).
    **kwargs
        As :class:`AdaptiveController` (A_hat, K, Ki, Gamma, P_hat0, filter, robust).
    """

    law = name = "concurrent-learning"
    has_kernels = True
    sampled_only = True
    _code = kn.LAW_CONCURRENT
    law_codes = (kn.LAW_CONCURRENT,)

    @scenario_names
    def __init__(
        self,
        model: RobotModel,
        *,
        stack_size: int | None = None,
        record_tol=0.05,
        lam_f=10.0,
        kappa=1.0,
        **kwargs,
    ):
        super().__init__(model, lam_f=lam_f, kappa=kappa, **kwargs)
        size = default_stack_size(model) if stack_size is None else stack_size
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise ModelError(f"stack_size must be a positive whole number, got {stack_size!r}")
        if size > MAX_STACK_SIZE:
            raise ModelError(
                f"stack_size must be at most {MAX_STACK_SIZE} slots per row, got {stack_size!r}"
            )
        self.stack_size = int(size)
        self.record_tol = float(record_tol)
        if not (np.isfinite(self.record_tol) and self.record_tol > 0):
            raise ModelError(f"record_tol must be positive, got {record_tol!r}")
        n, p = self.dof, self.n_parameters
        self._law_states(kn.concurrent_state_size(n, p, self.stack_size))

    def _law_fields(self) -> dict:
        return {"n_stack": self.stack_size, "record_tol": self.record_tol}

    def _work_memo_size(self) -> int:
        # each row's memo of its stack's eigen-decomposition (kernels.record_stack)
        sizes = [b.stop - b.start for b in self.model.blocks]
        return kn.stack_memo_size(sizes, self.stack_size)

    def stack(self, x):
        """(counts (n,), W_k (stack_size, n, p), A_hat tau_f,k (stack_size, n)) of a state x
        (W_k row i zero outside its block)."""
        n, p, s = self.dof, self.n_parameters, self.stack_size
        xl = np.asarray(x, float)[self.slice_law]
        o = n * p + n
        counts = xl[o : o + n].astype(int)
        o += 2 * n
        flat = xl[o : o + s * p].reshape(s, p)
        W = np.zeros((s, n, p))
        for i, b in enumerate(self.model.blocks):
            W[:, i, b] = flat[:, b]
        Y = xl[o + s * p : o + s * p + s * n].reshape(s, n)
        return counts, W, Y

    def result_extra(self, X, t=None) -> dict:
        """What the law claims to have identified (Result.extra, (N, n) each):
        ``identification``, the rate (1/s) at which its stack alone pulls the row's estimate
        to Eq. (24), kappa lambda_min(Gamma_i^1/2 sum_k nu_k w_k w_k^T Gamma_i^1/2) over the
        row's block; ``identified`` once that rate, integrated over time, reaches
        :data:`CL_CLAIM` (the stack alone has shrunk the error bound by e^CL_CLAIM); and
        ``stack_count``, the recorded points per row. ``t``: the output grid."""
        n, p, s = self.dof, self.n_parameters, self.stack_size
        xl = np.asarray(X, float)[:, self.slice_law]
        N = xl.shape[0]
        o = n * p + n
        counts = xl[:, o : o + n]
        o += 2 * n
        W = xl[:, o : o + s * p].reshape(N, s, p)
        out = np.empty((N, n))
        for i, b in enumerate(self.model.blocks):
            # the stack changes at few of the output points: each distinct stack once
            w_all = W[:, :, b]
            starts = np.flatnonzero(
                np.concatenate(([True], np.any(w_all[1:] != w_all[:-1], axis=(1, 2))))
            )
            w = w_all[starts]
            nu = 1.0 / (1.0 + np.einsum("tka,tka->tk", w, w))
            # sum_k nu_k w_k w_k^T, then Gamma_i^1/2 (.) Gamma_i^1/2 (Cholesky factor): by
            # matrix products (a three-operand einsum loops over every index, 8x slower)
            info = np.matmul((w * nu[:, :, None]).transpose(0, 2, 1), w)
            Lc = np.linalg.cholesky(self.Gamma[b, b])
            rate = self.kappa * np.linalg.eigvalsh(Lc.T @ info @ Lc)[:, 0]
            ends = [*starts[1:].tolist(), N]
            out[:, i] = np.repeat(rate, [e - a for a, e in zip(starts.tolist(), ends, strict=True)])
        if t is None or N < 2:
            claim = np.zeros((N, n), bool)
        else:
            dt = np.diff(np.asarray(t, float))[:, None]
            done = np.concatenate(
                [np.zeros((1, n)), np.cumsum(0.5 * (out[1:] + out[:-1]) * dt, axis=0)]
            )
            claim = done >= CL_CLAIM
        return {"identification": out, "identified": claim, "stack_count": counts.copy()}

    def stack_information(self, x) -> list[float]:
        """Smallest eigenvalue of each row's stacked information sum_k w_k w_k^T (its block)."""
        counts, W, _ = self.stack(x)
        out = []
        for i, blk in enumerate(self.model.blocks):
            w = W[: counts[i], i, blk]
            out.append(float(np.linalg.eigvalsh(w.T @ w)[0]) if counts[i] else 0.0)
        return out

    def describe(self) -> dict:
        out = super().describe()
        out.update(stack_size=self.stack_size, record_tol=self.record_tol)
        return out


__all__ = [
    "PDGravityController",
    "SlotineLiController",
    "CompositeController",
    "ConcurrentLearningController",
    "ordinary_parameter_map",
    "LAW_NAMES",
]
