"""The kernel-set protocol: which compiled kernels a model type has.

A kernel set is an importable module of Numba functions in the uniform signature of the
compiled loop, ``mass_matrix(q, P, geom, out)``, ``coriolis_matrix(q, qd, P, geom, out)``,
``gravity(q, P, geom, out)``, ``friction(qd, P, geom, out)`` and
``regressor(q, qd, qr_d, qr_dd, geom, out)``, plus ``geometry(model) -> geom``, the model's
structural constants. Each analytic model type registers its set here
(:func:`register_kernels`); a model with friction columns
(:class:`~adaptarm.models.friction.WithFriction`) has the set of its base model with the
friction kernels on top (bound by the compiled engine). Nothing here compiles anything: the
registry only names modules, so every layer above may ask it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .base import RobotModel


@dataclass(frozen=True)
class KernelSet:
    """Where a model's compiled kernels live and the structural constants they read.

    Attributes
    ----------
    module : str
        Importable module defining the kernels (for a friction set, a name for the set: the
        module is generated from ``base``).
    geometry : callable
        ``geometry(model) -> ndarray``: the ``geom`` array (lengths, g, ...) of one model.
    base : str, optional
        For a model with friction columns: the base model's kernel module.
    """

    module: str
    geometry: Callable[[RobotModel], np.ndarray]
    base: str | None = None


_KERNELS: dict[type, KernelSet] = {}


def register_kernels(model_type: type, module: str, geometry: Callable[[RobotModel], np.ndarray]):
    """Declare the compiled kernels of ``model_type`` (an analytic :class:`RobotModel`)."""
    _KERNELS[model_type] = KernelSet(module, geometry)


def kernels_for(model: RobotModel) -> KernelSet | None:
    """The kernel set of ``model``'s exact type, or None if it has none."""
    from .friction import WithFriction

    if type(model) is WithFriction:
        base = kernels_for(model.base)
        if base is None:
            return None
        return KernelSet(base.module + "+friction",
                         lambda m, g=base.geometry: m.kernel_geometry(
                             np.asarray(g(m.base), dtype=float)),
                         base=base.module)
    return _KERNELS.get(type(model))


def _register_builtin() -> None:
    from .planar_chain import PlanarChain
    from .two_link import TwoLinkPlanar

    register_kernels(TwoLinkPlanar, "adaptarm.models.kernels_two_link",
                     lambda model: np.zeros(0))
    register_kernels(PlanarChain, "adaptarm.models.kernels_planar_chain",
                     lambda model: np.asarray(model.geometry, float))


_register_builtin()

__all__ = ["KernelSet", "register_kernels", "kernels_for"]
