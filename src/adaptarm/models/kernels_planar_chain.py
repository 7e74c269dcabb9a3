"""Compiled kernels of :class:`adaptarm.models.planar_chain.PlanarChain` for the compiled loop:
the model's own ``planar_chain_*`` functions, compiled as they are (geom = [l_0..l_{n-1}, g])."""

from __future__ import annotations

import numba

from adaptarm.models.planar_chain import (
    planar_chain_coriolis_matrix,
    planar_chain_gravity,
    planar_chain_mass_matrix,
    planar_chain_regressor,
)

mass_matrix = numba.njit(cache=True, inline="always")(planar_chain_mass_matrix)
coriolis_matrix = numba.njit(cache=True, inline="always")(planar_chain_coriolis_matrix)
gravity = numba.njit(cache=True, inline="always")(planar_chain_gravity)
regressor = numba.njit(cache=True, inline="always")(planar_chain_regressor)


#: the rigid model has no joint friction: :func:`friction` gives zeros, which the compiled loop
#: then skips instead of adding
FRICTION = False


@numba.njit(cache=True, inline="always")
def friction(qd, P, geom, out):
    """Joint friction torques: none in the rigid model."""
    for i in range(qd.shape[0]):
        out[i] = 0.0
