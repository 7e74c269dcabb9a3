r"""Joint friction and rotor inertia (armature), which the paper leaves out, as a model wrapper.

Every real joint i adds, to row i of Eq. (4) only,

.. math:: I_{a,i}\,\ddot q_i + F_{v,i}\,\dot q_i + F_{c,i}\,\sigma(\dot q_i),
          \qquad \sigma(v) = \tanh(v / \varepsilon),

armature I_a (reflected rotor inertia, a constant added to the diagonal of D), viscous friction
F_v and Coulomb friction F_c. The Coulomb law is smoothed by tanh with a small velocity
``coulomb_smoothing`` = epsilon (rad/s or m/s) so that continuous integrators see a Lipschitz
right-hand side; it tends to F_c sign(qd) as epsilon -> 0.

These terms are linear in (I_a,i, F_v,i, F_c,i) and each involves joint i alone, so they are
row-decoupled by nature: they become three extra columns of block i of Psi (Eqs. 5-7),

.. math:: \psi_i^T \leftarrow [\psi_i^T,\ \ddot q_{r,i},\ \dot q_{r,i},\ \sigma(\dot q_i)],

in the Slotine-Li form (q_r' in the viscous column, so the closed loop, Eq. (19), gains the
dissipative term F_v r; q' in the Coulomb column, where it cancels exactly against the plant).
The armature keeps D symmetric positive definite and constant on the diagonal, so D' - 2C stays
skew (Property 2) with the base model's C.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from ..errors import ModelError
from .base import RobotModel, StoredModel

#: Extra columns per joint, in order.
FRICTION_TERMS = ("armature", "viscous", "coulomb")

#: Default Coulomb smoothing velocity epsilon of sigma(v) = tanh(v / epsilon), rad/s.
DEFAULT_COULOMB_SMOOTHING = 0.05


def _nonneg(name: str, value, n: int) -> np.ndarray:
    arr = np.array(0.0 if value is None else value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ModelError(f"{name} must be finite and non-negative, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def coulomb_law(qd, smoothing: float) -> np.ndarray:
    """sigma(qd) = tanh(qd / epsilon), the smoothed sign of the Coulomb friction law, over a
    NumPy array (the Python plants; the compiled kernels use :func:`coulomb_sigma`, the same
    law, whose libm tanh may differ from NumPy's in the last bit)."""
    return np.tanh(np.asarray(qd, np.float64) / smoothing)


def coulomb_sigma(v, eps):
    """sigma(v) = tanh(v / epsilon) of one joint velocity: the Coulomb law of every kernel."""
    return math.tanh(v / eps)


_coulomb_sigma = numba.njit(cache=True, inline="always")(coulomb_sigma)


def friction_columns(qd, qr_d, qr_dd, eps, fric_cols, out):
    """The friction columns of Psi, into ``out`` (n, p): [qr_dd_i, qr_d_i, sigma(qd_i)] at
    ``fric_cols[i]`` of row i (the other entries of ``out`` are left as they are)."""
    for i in range(qd.shape[0]):
        out[i, fric_cols[i, 0]] = qr_dd[i]
        out[i, fric_cols[i, 1]] = qr_d[i]
        out[i, fric_cols[i, 2]] = _coulomb_sigma(qd[i], eps)


def friction_torque(qd, P, eps, fric_cols, out):
    """F_v q' + F_c sigma(q') per joint, with F_v, F_c read from P at ``fric_cols``: the joint
    friction of every plant kernel (:mod:`adaptarm.plants.dynamics`)."""
    for i in range(qd.shape[0]):
        out[i] = P[fric_cols[i, 1]] * qd[i] + P[fric_cols[i, 2]] * _coulomb_sigma(qd[i], eps)


def add_armature(P, fric_cols, D):
    """D + diag(I_a), in place, with I_a read from P at ``fric_cols``."""
    for i in range(D.shape[0]):
        D[i, i] += P[fric_cols[i, 0]]


_jit = numba.njit(cache=True, inline="always")
friction_columns_jit = _jit(friction_columns)
friction_torque_jit = _jit(friction_torque)
add_armature_jit = _jit(add_armature)


class WithFriction(StoredModel):
    """A robot model with per-joint armature, viscous and Coulomb friction (module docstring).

    Parameters
    ----------
    model : RobotModel
        The rigid-body model (two-link, URDF, ...).
    viscous, coulomb, armature : array_like, shape (n,) or scalar, default 0
        True F_v (N m s/rad), F_c (N m) and I_a (kg m^2) per joint (N s/m, N and kg for
        prismatic joints).
    coulomb_smoothing : float, default 0.05
        epsilon of sigma(v) = tanh(v / epsilon), rad/s.

    Notes
    -----
    ``parameters`` appends (I_a,i, F_v,i, F_c,i) to block i of the base model's P. ``bias``
    includes the friction torques, so an :class:`~adaptarm.plants.AnalyticPlant` of this model
    is the base plant with friction and armature.
    """

    def __init__(
        self,
        model: RobotModel,
        *,
        viscous=0.0,
        coulomb=0.0,
        armature=0.0,
        coulomb_smoothing: float = DEFAULT_COULOMB_SMOOTHING,
    ):
        if isinstance(model, WithFriction):
            raise ModelError("friction model: the base model already has friction columns")
        n = model.dof
        self.base = model
        self.name = model.name
        self.viscous = _nonneg("viscous friction", viscous, n)
        self.coulomb = _nonneg("Coulomb friction", coulomb, n)
        self.armature = _nonneg("armature", armature, n)
        eps = float(coulomb_smoothing)
        if not (np.isfinite(eps) and eps > 0):
            raise ModelError(
                f"coulomb_smoothing must be finite and positive, got {coulomb_smoothing}"
            )
        self.coulomb_smoothing = eps
        k = len(FRICTION_TERMS)
        blocks, names, base_cols = [], [], []
        P_rows: list[Any] = []  # arrays and lists of numbers
        start = 0
        base_P = np.asarray(model.parameters, float)
        base_names = model.parameter_names
        for i, blk in enumerate(model.blocks):
            m = blk.stop - blk.start
            blocks.append(slice(start, start + m + k))
            P_rows += [base_P[blk], [self.armature[i], self.viscous[i], self.coulomb[i]]]
            names += list(base_names[blk]) + [f"{t}_{i + 1}" for t in FRICTION_TERMS]
            base_cols.append(np.arange(start, start + m))
            start += m + k
        self._n = model.dof
        self._blocks = tuple(blocks)
        P = np.concatenate(P_rows)
        P.setflags(write=False)
        self._P = P
        self._names = tuple(names)
        self._base_cols = np.concatenate(base_cols)
        self._fric_cols = np.array(
            [[b.stop - k + j for j in range(k)] for b in blocks], dtype=np.int64
        ).reshape(n, k)

    def __getattr__(self, name):  # pin_model, physical, source, ... of the base model
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def mass_matrix(self, q):
        """D(q) + diag(I_a) (kernel :func:`add_armature`)."""
        D = np.array(self.base.mass_matrix(q), dtype=float)
        add_armature_jit(self._P, self._fric_cols, D)
        return D

    def coriolis_matrix(self, q, qd):
        """The base model's Christoffel C(q, q') (armature is constant)."""
        return self.base.coriolis_matrix(q, qd)

    def gravity(self, q):
        return self.base.gravity(q)

    def friction(self, qd) -> np.ndarray:
        """F_v q' + F_c sigma(q'), per joint (kernel :func:`friction_torque`)."""
        out = np.empty(self.dof)
        friction_torque_jit(
            np.ascontiguousarray(qd, dtype=float),
            self._P,
            self.coulomb_smoothing,
            self._fric_cols,
            out,
        )
        return out

    def bias(self, q, qd):
        """C(q, q') q' + G(q) + F_v q' + F_c sigma(q'): all but the inertial term."""
        qd = np.asarray(qd, float)
        return self.base.bias(q, qd) + self.friction(qd)

    def regressor(self, q, qd, qr_d, qr_dd):
        """Psi with [qr_dd_i, qr_d_i, sigma(qd_i)] appended to block i.

        ``regressor(q, qd, qr_d, qr_dd) @ parameters`` equals
        (D + diag I_a) qr_dd + C(q, qd) qr_d + G + F_v qr_d + F_c sigma(qd).
        """
        qd = np.asarray(qd, float)
        n = self.dof
        Psi = np.zeros((n, self._P.size))
        Psi[:, self._base_cols] = self.base.regressor(q, qd, qr_d, qr_dd)
        asc = np.ascontiguousarray
        friction_columns_jit(
            asc(qd, dtype=float),
            asc(qr_d, dtype=float),
            asc(qr_dd, dtype=float),
            self.coulomb_smoothing,
            self._fric_cols,
            Psi,
        )
        return Psi

    def kernel_geometry(self, base_geom) -> np.ndarray:
        """``geom`` of the compiled friction kernels (:mod:`adaptarm.models.kernels_friction`):
        [len(base_geom), base_geom, epsilon, p_base, base_cols, fric_cols] as floats."""
        return np.concatenate(
            (
                [len(base_geom)],
                base_geom,
                [self.coulomb_smoothing],
                [self._base_cols.size],
                self._base_cols,
                self._fric_cols.ravel(),
            )
        ).astype(float)

    def __repr__(self) -> str:
        return f"<WithFriction of {self.base!r}: parameters={self.n_parameters}>"


__all__ = ["WithFriction", "FRICTION_TERMS", "coulomb_law", "DEFAULT_COULOMB_SMOOTHING"]
