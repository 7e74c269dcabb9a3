"""Compiled kernels of a URDF robot (:class:`adaptarm.models.urdf.UrdfRobot`) for the compiled
loop: the Featherstone recursions of :mod:`adaptarm.models.urdf_kernels` in the loop's uniform
signatures.

``geom`` is the robot's :class:`~adaptarm.models.urdf_kernels.KernelArrays` (a named tuple of
arrays: its kinematic tree, its bodies' inertias, the gather indices of Psi and the work arrays
of the recursions), so one compiled loop serves every URDF robot: the robot is data, not code.

How P relates: the plant kernels (``mass_matrix``, ``coriolis_matrix``, ``gravity``,
``mass_bias``) compute D, C, G from the inertias packed in ``geom`` (the robot's Pinocchio
model) and do not read ``P``; the robot's true parameter vector ``P = robot.parameters`` is the
image of those inertias under the base-parameter map of Eqs. (5)-(7), so that
Psi(q, q', q', q'') P = D q'' + C q' + G holds exactly (to rounding). Hence a loop whose plant
and controller share ``geom`` (:func:`adaptarm.jit.capability.supports` checks it) has
the plant of Eq. (4) of that robot, whatever P the plant's arrays carry.

Optional hooks the loop uses where a kernel set has them: ``mass_bias`` (D and C q' + G in one
pass of the recursions: CRBA, then RNEA with q'' = 0, instead of forming C) and ``workspace``
(a copy of ``geom`` with its own work arrays, taken once per run, so that the runs of a batch
on several threads never share scratch memory).
"""

import numpy as np
from numba import njit

from adaptarm.models.urdf_kernels import KernelArrays
from adaptarm.models.urdf_kernels import bias as urdf_bias
from adaptarm.models.urdf_kernels import coriolis_matrix as urdf_coriolis
from adaptarm.models.urdf_kernels import gravity as urdf_gravity
from adaptarm.models.urdf_kernels import mass_and_bias as urdf_mass_and_bias
from adaptarm.models.urdf_kernels import mass_matrix as urdf_mass
from adaptarm.models.urdf_kernels import regressor as urdf_regressor

#: the kernels allocate nothing (their work arrays live in ``geom``): the loop may run them
#: without reference counting
ALLOCATES = False


@njit(cache=True, inline="always")
def mass_matrix(q, P, geom, out):
    """D(q) (composite-rigid-body algorithm; ``P`` unused, module docstring)."""
    urdf_mass(q, geom, out)


@njit(cache=True, inline="always")
def coriolis_matrix(q, qd, P, geom, out):
    """The Christoffel C(q, q') (``P`` unused)."""
    urdf_coriolis(q, qd, geom, out)


@njit(cache=True, inline="always")
def gravity(q, P, geom, out):
    """G(q) (``P`` unused)."""
    urdf_gravity(q, geom, out)


@njit(cache=True, inline="always")
def bias(q, qd, P, geom, out):
    """C(q, q') q' + G(q) by the recursive Newton-Euler algorithm (``P`` unused)."""
    urdf_bias(q, qd, geom, out)


@njit(cache=True, inline="always")
def mass_bias(q, qd, P, geom, D, h):
    """D(q) into ``D`` and C(q, q') q' + G(q) into ``h``, sharing one kinematics pass."""
    urdf_mass_and_bias(q, qd, geom, D, h)


#: the rigid model has no joint friction: :func:`friction` gives zeros, which the compiled loop
#: then skips instead of adding
FRICTION = False


@njit(cache=True, inline="always")
def friction(qd, P, geom, out):
    """Joint friction torques: none in the rigid model."""
    for i in range(qd.shape[0]):
        out[i] = 0.0


@njit(cache=True, inline="always")
def regressor(q, qd, qr_d, qr_dd, geom, out):
    """The row-decoupled, base-reduced Psi of Eqs. (5)-(7) (one polarisation pass)."""
    urdf_regressor(q, qd, qr_d, qr_dd, geom, out)


@njit(cache=True)
def workspace(geom):
    """``geom`` with fresh work arrays of its own (the robot's arrays shared, read-only)."""
    return KernelArrays(
        geom.parent,
        geom.kind,
        geom.axis,
        geom.place_R,
        geom.place_p,
        geom.mass,
        geom.lever,
        geom.inertia,
        geom.gravity,
        geom.psi_rows,
        geom.psi_cols,
        np.zeros_like(geom.R0),
        np.zeros_like(geom.p0),
        np.zeros_like(geom.S),
        np.zeros_like(geom.Sd),
        np.zeros_like(geom.V),
        np.zeros_like(geom.W),
        np.zeros_like(geom.Acc),
        np.zeros_like(geom.I0),
        np.zeros_like(geom.B0),
        np.zeros_like(geom.F),
        np.zeros_like(geom.Y),
        np.zeros_like(geom.blk),
        np.zeros_like(geom.M),
        np.zeros_like(geom.h),
        np.zeros_like(geom.v6),
        np.zeros_like(geom.m3),
        np.zeros_like(geom.v3),
        np.zeros_like(geom.u),
    )


def prewarm(geom):
    """Call the recursions the compiled loop calls as compiled functions of their own, from
    Python, with the argument types the loop gives them (``geom`` through :func:`workspace`,
    C-contiguous float vectors and matrices), in the reverse of the order in which the loop's
    compile reaches them: Numba compiles them into its disk cache, where the loop's compile
    in another process finds them (:mod:`adaptarm.jit.prewarm`)."""
    g = workspace.py_func(geom)
    n = g.parent.shape[0]
    p = g.psi_rows.shape[0]
    q, qd = np.zeros(n), np.zeros(n)
    D, h = np.empty((n, n)), np.empty(n)
    urdf_mass_and_bias(q, qd, g, D, h)
    urdf_mass(q, g, D)
    urdf_regressor(q, qd, qd, qd, g, np.empty((n, p)))
