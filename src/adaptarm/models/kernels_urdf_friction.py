"""Compiled kernels of a URDF robot with friction columns (:class:`adaptarm.models.friction.
WithFriction` of a :class:`~adaptarm.models.urdf.UrdfRobot`) in the loop's uniform signatures.

The URDF set's own friction module (its ``geom`` is a structure, which the generic friction
template :mod:`adaptarm.models.kernels_friction` cannot flatten): ``geom`` is the tuple
``(arrays, eps, base_cols, fric_cols)`` of the base robot's
:class:`~adaptarm.models.urdf_kernels.KernelArrays`, the Coulomb smoothing epsilon (an array
of one), the columns of the base parameters in P and the friction columns of each row
(:class:`WithFriction`). ``P`` is the WithFriction model's: the rigid-body kernels do not read
it (:mod:`adaptarm.models.kernels_urdf`), the friction and armature kernels of
:mod:`adaptarm.models.friction` read I_a, F_v, F_c from it. Nothing here allocates.
"""

import numpy as np
from numba import njit

from adaptarm.models.friction import add_armature_jit, friction_columns_jit, friction_torque_jit
from adaptarm.models.kernels_urdf import workspace as urdf_workspace
from adaptarm.models.urdf_kernels import coriolis_matrix as urdf_coriolis
from adaptarm.models.urdf_kernels import gravity as urdf_gravity
from adaptarm.models.urdf_kernels import mass_and_bias as urdf_mass_and_bias
from adaptarm.models.urdf_kernels import mass_matrix as urdf_mass
from adaptarm.models.urdf_kernels import regressor_at as urdf_regressor_at

ALLOCATES = False


@njit(cache=True, inline="always")
def mass_matrix(q, P, geom, out):
    """D(q) + diag(I_a)."""
    urdf_mass(q, geom[0], out)
    add_armature_jit(P, geom[3], out)


@njit(cache=True, inline="always")
def coriolis_matrix(q, qd, P, geom, out):
    """The rigid robot's Christoffel C(q, q') (the armature is constant)."""
    urdf_coriolis(q, qd, geom[0], out)


@njit(cache=True, inline="always")
def gravity(q, P, geom, out):
    urdf_gravity(q, geom[0], out)


@njit(cache=True, inline="always")
def mass_bias(q, qd, P, geom, D, h):
    """D(q) + diag(I_a) into ``D``, C(q, q') q' + G(q) into ``h`` (one kinematics pass)."""
    urdf_mass_and_bias(q, qd, geom[0], D, h)
    add_armature_jit(P, geom[3], D)


@njit(cache=True, inline="always")
def friction(qd, P, geom, out):
    """F_v q' + F_c sigma(q')."""
    friction_torque_jit(qd, P, geom[1][0], geom[3], out)


@njit(cache=True, inline="always")
def regressor(q, qd, qr_d, qr_dd, geom, out):
    """Psi with [qr_dd_i, qr_d_i, sigma(qd_i)] appended to block i (the base robot's Psi of
    Eqs. (5)-(7) at the columns ``base_cols``)."""
    urdf_regressor_at(q, qd, qr_d, qr_dd, geom[0], geom[2], out)
    friction_columns_jit(qd, qr_d, qr_dd, geom[1][0], geom[3], out)


@njit(cache=True)
def workspace(geom):
    """``geom`` with the base robot's work arrays of its own."""
    return (urdf_workspace(geom[0]), geom[1], geom[2], geom[3])


def geometry(model):
    """The ``geom`` of a WithFriction model of a URDF robot (module docstring)."""
    from adaptarm.models.urdf_kernels import kernel_arrays

    return (
        kernel_arrays(model.base, private=True),
        np.array([model.coulomb_smoothing]),
        np.ascontiguousarray(model._base_cols, dtype=np.int64),
        np.ascontiguousarray(model._fric_cols, dtype=np.int64),
    )


def geometry_key(geom) -> bytes:
    """The model a ``geom`` packs (the base robot's structure and the friction layout)."""
    from adaptarm.models.urdf_kernels import structure_key

    return structure_key(geom[0]) + b"".join(np.ascontiguousarray(a).tobytes() for a in geom[1:])
