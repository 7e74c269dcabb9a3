"""Compiled kernels of a model with friction columns (:class:`adaptarm.models.friction.
WithFriction`), in the uniform signature of the compiled loop, over a base model's kernels.

A template like the loop: :func:`adaptarm.simulation.compiled.engine.kernels_for` binds it to the base
model's kernel set by rewriting the import marked ``BASE`` (generated module in the cache
folder). ``geom`` is :meth:`WithFriction.kernel_geometry`: [len(base geom), base geom, epsilon,
p_base, base_cols, fric_cols]. The friction equations are the model's own kernels
(:func:`~adaptarm.models.friction.friction_columns`, ``friction_torque``, ``add_armature``).
Only absolute imports may appear here.
"""

import numpy as np
from numba import njit

from adaptarm.models.friction import add_armature_jit, friction_columns_jit, friction_torque_jit
from adaptarm.models.kernels_two_link import coriolis_matrix as base_coriolis, gravity as base_gravity, mass_matrix as base_mass, regressor as base_regressor  # BASE

_CACHE = __name__ != "adaptarm.models.kernels_friction"


@njit(cache=_CACHE, inline="always")
def _layout(geom, n):
    nb = int(geom[0])
    eps = geom[1 + nb]
    pb = int(geom[2 + nb])
    o = 3 + nb
    base_cols = np.empty(pb, dtype=np.int64)
    for j in range(pb):
        base_cols[j] = int(geom[o + j])
    o += pb
    fric = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for k in range(3):
            fric[i, k] = int(geom[o + 3 * i + k])
    return geom[1:1 + nb], eps, base_cols, fric


@njit(cache=_CACHE, inline="always")
def _base_parameters(P, base_cols):
    Pb = np.empty(base_cols.shape[0])
    for j in range(base_cols.shape[0]):
        Pb[j] = P[base_cols[j]]
    return Pb


@njit(cache=_CACHE)
def mass_matrix(q, P, geom, out):
    """D(q) + diag(I_a)."""
    bgeom, eps, base_cols, fric = _layout(geom, q.shape[0])
    base_mass(q, _base_parameters(P, base_cols), bgeom, out)
    add_armature_jit(P, fric, out)


@njit(cache=_CACHE)
def coriolis_matrix(q, qd, P, geom, out):
    """The base model's C(q, q')."""
    bgeom, eps, base_cols, fric = _layout(geom, q.shape[0])
    base_coriolis(q, qd, _base_parameters(P, base_cols), bgeom, out)


@njit(cache=_CACHE)
def gravity(q, P, geom, out):
    bgeom, eps, base_cols, fric = _layout(geom, q.shape[0])
    base_gravity(q, _base_parameters(P, base_cols), bgeom, out)


@njit(cache=_CACHE)
def friction(qd, P, geom, out):
    """F_v q' + F_c sigma(q')."""
    bgeom, eps, base_cols, fric = _layout(geom, qd.shape[0])
    friction_torque_jit(qd, P, eps, fric, out)


@njit(cache=_CACHE)
def regressor(q, qd, qr_d, qr_dd, geom, out):
    """Psi with [qr_dd_i, qr_d_i, sigma(qd_i)] appended to block i."""
    n = q.shape[0]
    bgeom, eps, base_cols, fric = _layout(geom, n)
    Pb = np.empty((n, base_cols.shape[0]))
    base_regressor(q, qd, qr_d, qr_dd, bgeom, Pb)
    for i in range(n):
        for j in range(out.shape[1]):
            out[i, j] = 0.0
        for j in range(base_cols.shape[0]):
            out[i, base_cols[j]] = Pb[i, j]
    friction_columns_jit(qd, qr_d, qr_dd, eps, fric, out)
