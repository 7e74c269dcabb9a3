"""Compiled kernels of the paper's two-link arm in the uniform signature of the compiled loop.

The equations are those of :mod:`adaptarm.models.two_link` (``two_link_*``), compiled as they
are; the thin wrappers only add the ``geom`` argument (structural constants, unused here) that
every kernel set shares:

- ``mass_matrix(q, P, geom, out)``: D(q), (n, n)
- ``coriolis_matrix(q, qd, P, geom, out)``: C(q, q'), (n, n)
- ``gravity(q, P, geom, out)``: G(q), (n,)
- ``regressor(q, qd, qr_d, qr_dd, geom, out)``: Psi, (n, p)
- ``friction(qd, P, geom, out)``: joint friction torques, (n,) (zero for the rigid arm)

and the optional hook ``dynamics(q, qd, P, geom, D, Cm, G)``: D, C and G in one pass
(:func:`adaptarm.models.two_link.two_link_dynamics`, each sine and cosine taken once).
"""

from __future__ import annotations

import numba

from adaptarm.models.two_link import (
    two_link_coriolis_matrix,
    two_link_dynamics,
    two_link_gravity,
    two_link_mass_matrix,
    two_link_regressor,
)

#: the kernels allocate nothing (the compiled loop's RK4 then skips reference counting)
ALLOCATES = False

_mass = numba.njit(cache=True, inline="always")(two_link_mass_matrix)
_coriolis = numba.njit(cache=True, inline="always")(two_link_coriolis_matrix)
_gravity = numba.njit(cache=True, inline="always")(two_link_gravity)
_regressor = numba.njit(cache=True, inline="always")(two_link_regressor)
_dynamics = numba.njit(cache=True, inline="always")(two_link_dynamics)


@numba.njit(cache=True, inline="always")
def mass_matrix(q, P, geom, out):
    _mass(q, P, out)


@numba.njit(cache=True, inline="always")
def coriolis_matrix(q, qd, P, geom, out):
    _coriolis(q, qd, P, out)


@numba.njit(cache=True, inline="always")
def gravity(q, P, geom, out):
    _gravity(q, P, out)


@numba.njit(cache=True, inline="always")
def dynamics(q, qd, P, geom, D, Cm, G):
    """D, C and G in one pass, each sine and cosine once (the loop's optional hook)."""
    _dynamics(q, qd, P, D, Cm, G)


@numba.njit(cache=True, inline="always")
def regressor(q, qd, qr_d, qr_dd, geom, out):
    _regressor(q, qd, qr_d, qr_dd, out)


#: the rigid model has no joint friction: :func:`friction` gives zeros, which the compiled loop
#: then skips instead of adding
FRICTION = False
#: the arm's size (n, p): the compiled loop's work arrays take it when it compiles
SHAPE = (2, 8)


@numba.njit(cache=True, inline="always")
def friction(qd, P, geom, out):
    """Joint friction torques: none in the rigid model."""
    for i in range(qd.shape[0]):
        out[i] = 0.0
