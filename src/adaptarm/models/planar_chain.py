"""An n-link planar chain of revolute joints in a vertical plane, analytic and row-decoupled.

Link k (0-based) has length l_k, mass m_k, centre of mass at lc_k along the link and inertia I_k
about it; joint angles q are relative, absolute link angles theta_j = q_0 + ... + q_j, gravity
g acts along -y. Per link the dynamics are linear in m_k, h_k = m_k lc_k and
J_k = I_k + m_k lc_k^2. With S_j = sum_{k>j} m_k and B_j = l_j S_j + h_j the kinetic energy is
1/2 theta'^T M(theta) theta' with

    M_jj = l_j^2 S_j + J_j,   M_jl = l_min(j,l) B_max(j,l) cos(theta_j - theta_l)   (j != l),

the Christoffel matrix in theta is C_jl = l_min B_max sin(theta_j - theta_l) theta'_l (C_jj = 0)
and G_j = g B_j cos(theta_j). With theta = T q (T lower triangular ones), Eq. (4) holds with
D = T^T M T, C = T^T C_theta T, G = T^T G_theta; D' - 2C stays skew (Property 2).

Row-decoupled parameters (Eqs. 5-7): row i depends on m_k for k > i and on h_k, J_k for k >= i
only, so its block is p_i = [m_{i+1..n-1}, h_{i..n-1}, J_{i..n-1}] (3 (n - i) - 1 entries, one
copy per row). For n = 2 this is the paper's arm with P4, P5 split into (m, h) times a known g.

The equations are scalar kernels ``planar_chain_*`` (indexing and ``math`` only) in the uniform
signature of :mod:`adaptarm.simulation.compiled`; the model calls their compiled versions, and the
compiled closed loop compiles the same functions.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..errors import ModelError
from .base import StoredModel


# ----------------------------------------------------------------------------- scalar kernels
@numba.njit(cache=True, inline="always")
def _chain_block_offset(n, i):
    """Start of row i's block in P: sum over rows r < i of 3 (n - r) - 1."""
    return i * (3 * n - 1) - 3 * (i * (i - 1)) // 2


@numba.njit(cache=True, inline="always")
def _chain_physical(P, n, m, h, J):
    """m_k, h_k, J_k from row 0's block (m_0 does not enter the dynamics: set to 0)."""
    m[0] = 0.0
    for k in range(1, n):
        m[k] = P[k - 1]
    for k in range(n):
        h[k] = P[n - 1 + k]
        J[k] = P[2 * n - 1 + k]


@numba.njit(cache=True, inline="always")
def _chain_prepare(q, P, geom, theta, S, B, m, h, J):
    n = q.shape[0]
    _chain_physical(P, n, m, h, J)
    acc = 0.0
    for j in range(n):
        acc += q[j]
        theta[j] = acc
    tail = 0.0
    for j in range(n - 1, -1, -1):
        S[j] = tail
        B[j] = geom[j] * tail + h[j]
        tail += m[j]


@numba.njit(cache=True, inline="always")
def _suffix_both(out, n):
    """out <- T^T out T for T lower triangular ones (suffix sums over rows and columns)."""
    for a in range(n):
        for b in range(n - 2, -1, -1):
            out[a, b] += out[a, b + 1]
    for b in range(n):
        for a in range(n - 2, -1, -1):
            out[a, b] += out[a + 1, b]


def planar_chain_mass_matrix(q, P, geom, out):
    """D(q) = T^T M(theta) T into ``out`` (n, n); geom = [l_0..l_{n-1}, g]."""
    n = q.shape[0]
    W = np.empty((6, n))
    theta, S, B, m, h, J = W[0], W[1], W[2], W[3], W[4], W[5]
    _chain_prepare(q, P, geom, theta, S, B, m, h, J)
    for j in range(n):
        out[j, j] = geom[j] ** 2 * S[j] + J[j]
        for l in range(j + 1, n):
            v = geom[j] * B[l] * math.cos(theta[j] - theta[l])
            out[j, l] = v
            out[l, j] = v
    _suffix_both(out, n)
    return out


def planar_chain_coriolis_matrix(q, qd, P, geom, out):
    """Christoffel C(q, q') = T^T C_theta(theta, T q') T into ``out`` (n, n)."""
    n = q.shape[0]
    W = np.empty((6, n))
    theta, S, B, m, h, J = W[0], W[1], W[2], W[3], W[4], W[5]
    _chain_prepare(q, P, geom, theta, S, B, m, h, J)
    omega = np.empty(n)
    acc = 0.0
    for j in range(n):
        acc += qd[j]
        omega[j] = acc
    for j in range(n):
        out[j, j] = 0.0
        for l in range(n):
            if l != j:
                lo = min(j, l)
                hi = max(j, l)
                out[j, l] = geom[lo] * B[hi] * math.sin(theta[j] - theta[l]) * omega[l]
    _suffix_both(out, n)
    return out


def planar_chain_gravity(q, P, geom, out):
    """G(q) = T^T G_theta, G_theta_j = g B_j cos(theta_j), into ``out`` (n,)."""
    n = q.shape[0]
    W = np.empty((6, n))
    theta, S, B, m, h, J = W[0], W[1], W[2], W[3], W[4], W[5]
    _chain_prepare(q, P, geom, theta, S, B, m, h, J)
    g = geom[n]
    acc = 0.0
    for j in range(n - 1, -1, -1):
        acc += g * B[j] * math.cos(theta[j])
        out[j] = acc
    return out


def planar_chain_regressor(q, qd, qr_d, qr_dd, geom, out):
    """Row-decoupled regressor Psi (n, p) with Psi P = D qr'' + C(q, q') qr' + G (Eqs. 5-7).

    In theta coordinates (alpha = T qr'', omega = T q', rho = T qr',
    phi_jl = cos(theta_j - theta_l) alpha_l + sin(theta_j - theta_l) omega_l rho_l) row a is
    the sum over j >= a of the derivatives of w_j = M_j. alpha + C_theta_j. rho + G_theta_j:
    J_k: alpha_k; h_k: [sum_{l<k} l_l phi_kl + g cos theta_k] + sum_{a<=j<k} l_j phi_jk;
    m_k: sum_{a<=j<k} [l_j^2 alpha_j + g l_j cos theta_j + sum_{l<k, l!=j} l_j l_l phi_jl].
    """
    n = q.shape[0]
    g = geom[n]
    W = np.empty((4, n))
    theta, alpha, omega, rho = W[0], W[1], W[2], W[3]
    phi = np.empty((n, n))
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for j in range(n):
        a0 += q[j]
        a1 += qr_dd[j]
        a2 += qd[j]
        a3 += qr_d[j]
        theta[j] = a0
        alpha[j] = a1
        omega[j] = a2
        rho[j] = a3
    for j in range(n):
        for l in range(n):
            d = theta[j] - theta[l]
            phi[j, l] = math.cos(d) * alpha[l] + math.sin(d) * omega[l] * rho[l]
    for a in range(n):
        for c in range(out.shape[1]):
            out[a, c] = 0.0
    for a in range(n):
        off = _chain_block_offset(n, a)
        nm = n - 1 - a
        for k in range(a, n):
            # J_k
            out[a, off + nm + (n - a) + (k - a)] = alpha[k]
            # h_k
            v = g * math.cos(theta[k])
            for l in range(k):
                v += geom[l] * phi[k, l]
            for j in range(a, k):
                v += geom[j] * phi[j, k]
            out[a, off + nm + (k - a)] = v
            # m_k (k > a)
            if k > a:
                v = 0.0
                for j in range(a, k):
                    v += geom[j] ** 2 * alpha[j] + g * geom[j] * math.cos(theta[j])
                    for l in range(k):
                        if l != j:
                            v += geom[j] * geom[l] * phi[j, l]
                out[a, off + (k - a - 1)] = v
    return out


_mass_jit = numba.njit(cache=True)(planar_chain_mass_matrix)
_coriolis_jit = numba.njit(cache=True)(planar_chain_coriolis_matrix)
_gravity_jit = numba.njit(cache=True)(planar_chain_gravity)
_regressor_jit = numba.njit(cache=True)(planar_chain_regressor)


# ----------------------------------------------------------------------------------- the model
class PlanarChain(StoredModel):
    """n revolute links in a vertical plane (see the module docstring for the equations).

    Parameters
    ----------
    lengths, masses, com, inertias : array_like, shape (n,)
        l_k (m), m_k (kg), lc_k (m, centre of mass from joint k along the link) and I_k
        (kg m^2, about the centre of mass), SI units.
    g : float
        Gravity, m/s^2 (along -y; 0 for a horizontal arm).
    """

    def __init__(self, lengths, masses, com, inertias, *, g: float = 9.81, name: str | None = None):
        arrs = [np.array(v, dtype=float).reshape(-1) for v in (lengths, masses, com, inertias)]
        n = arrs[0].size
        labels = ("lengths", "masses", "com", "inertias")
        for lab, a in zip(labels, arrs, strict=True):
            if a.size != n or n < 1:
                raise ModelError(f"planar chain: {lab} must have one entry per link ({n})")
            if not np.all(np.isfinite(a)):
                raise ModelError(f"planar chain: {lab} must be finite")
        l, m, lc, I = arrs
        if np.any(l <= 0) or np.any(m <= 0) or np.any(I < 0) or np.any(lc < 0):
            raise ModelError(
                "planar chain: lengths and masses must be positive, com and inertias non-negative"
            )
        if not math.isfinite(g):
            raise ModelError("planar chain: g must be finite")
        self._n = n
        self.lengths, self.masses, self.com, self.inertias, self.g = l, m, lc, I, float(g)
        h = m * lc
        J = I + m * lc**2
        P: list[float] = []
        names: list[str] = []
        blocks: list[slice] = []
        for i in range(n):
            start = len(P)
            for k in range(i + 1, n):
                P.append(m[k])
                names.append(f"row{i + 1}_m{k + 1}")
            for k in range(i, n):
                P.append(h[k])
                names.append(f"row{i + 1}_h{k + 1}")
            for k in range(i, n):
                P.append(J[k])
                names.append(f"row{i + 1}_J{k + 1}")
            blocks.append(slice(start, len(P)))
        self._P = np.array(P)
        self._P.setflags(write=False)
        self._names = tuple(names)
        self._blocks = tuple(blocks)
        self.geometry = np.append(l, self.g)
        self.geometry.setflags(write=False)
        self.name = name or f"planar-{n}link"

    @classmethod
    def example(cls, n: int = 3) -> PlanarChain:
        """A uniform-rod chain: l = 0.5, 0.4, ... m, m = 3, 2, ... kg (example numbers)."""
        l = np.linspace(0.5, 0.3, n) if n > 1 else np.array([0.5])
        m = np.linspace(3.0, 1.0, n) if n > 1 else np.array([3.0])
        return cls(l, m, l / 2, m * l**2 / 12, name=f"planar-{n}link")

    # ------------------------------------------------------------------------------ payload
    def payload_delta(self, payload) -> np.ndarray:
        """dP of a payload on the last link (:class:`~adaptarm.models.payload.Payload`), linear
        in its inertial parameters (m, m c_x, I_zz at the link frame's origin): the last
        link's m, h = m lc and J = I + m lc^2 grow by exactly these, and every row's block
        holds one copy of each (``row{i}_m{n}`` for rows i < n, ``row{i}_h{n}``,
        ``row{i}_J{n}``)."""
        m, h, J = payload.planar(f"the planar chain {self.name!r}")
        n = self._n
        add = {f"_m{n}": m, f"_h{n}": h, f"_J{n}": J}
        dP = np.zeros(self._P.size)
        for j, name in enumerate(self._names):
            dP[j] = add.get(name[name.index("_") :], 0.0)
        return dP

    def payload_parameters(self, payload) -> np.ndarray:
        """P' = P + dP with a payload on the last link (:meth:`payload_delta`)."""
        return self._P + self.payload_delta(payload)

    def with_payload(self, payload) -> PlanarChain:
        """The chain with the payload rigidly attached to its last link (its mass, centre of
        mass and inertia combined; same lengths and g)."""
        m, h, J = payload.planar(f"the planar chain {self.name!r}")
        masses, com, inertias = self.masses.copy(), self.com.copy(), self.inertias.copy()
        mk, lck, Ik = masses[-1], com[-1], inertias[-1]
        mn = mk + m
        lcn = (mk * lck + h) / mn
        masses[-1], com[-1] = mn, lcn
        inertias[-1] = max(0.0, Ik + mk * lck**2 + J - mn * lcn**2)
        return PlanarChain(self.lengths, masses, com, inertias, g=self.g, name=self.name)

    def _q(self, v):
        return np.ascontiguousarray(v, dtype=float)

    def mass_matrix(self, q):
        n = self._n
        return _mass_jit(self._q(q), self._P, self.geometry, np.empty((n, n)))

    def coriolis_matrix(self, q, qd):
        n = self._n
        return _coriolis_jit(self._q(q), self._q(qd), self._P, self.geometry, np.empty((n, n)))

    def gravity(self, q):
        return _gravity_jit(self._q(q), self._P, self.geometry, np.empty(self._n))

    def regressor(self, q, qd, qr_d, qr_dd):
        return _regressor_jit(
            self._q(q),
            self._q(qd),
            self._q(qr_d),
            self._q(qr_dd),
            self.geometry,
            np.empty((self._n, self._P.size)),
        )
