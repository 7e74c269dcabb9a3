"""The kernel-set protocol: which compiled kernels a model type has.

A kernel set is an importable module of Numba functions in the uniform signature of the
compiled loop, ``mass_matrix(q, P, geom, out)``, ``coriolis_matrix(q, qd, P, geom, out)``,
``gravity(q, P, geom, out)``, ``friction(qd, P, geom, out)`` and
``regressor(q, qd, qr_d, qr_dd, geom, out)``, plus ``geometry(model) -> geom``, the model's
structural constants: a float array for the analytic models, any Numba-typable structure
otherwise (a URDF robot's is a named tuple of arrays, :mod:`adaptarm.models.kernels_urdf`: the
loop is compiled once per kernel set, so one signature serves every robot of the set). A set
may add the optional hooks ``mass_bias(q, qd, P, geom, D, h)`` (D and C q' + G in one pass)
and ``workspace(geom)`` (``geom`` with private work arrays, taken once per run), which the loop
uses where they exist. Each model type registers its set here (:func:`register_kernels`; the
URDF robot from its own module); a model with friction columns
(:class:`~adaptarm.models.friction.WithFriction`) has the set of its base model with the
friction kernels on top (bound by the compiled engine, or the base set's own ``friction``
module). Nothing here compiles anything: the registry only names modules, so every layer above
may ask it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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
    key : callable, optional
        ``key(geom) -> bytes``: what identifies a geom's model (two geoms with equal keys give
        the same kernels' results); default the bytes of the float array.
    friction : str, optional
        A kernel module of its own for this set's models with friction columns (its
        ``geometry`` function packs a WithFriction model); default the engine's friction
        template over this set.
    """

    module: str
    geometry: Callable[[Any], Any]  # the registered model type -> its geometry
    base: str | None = None
    key: Callable[[Any], bytes] | None = None
    friction: str | None = None

    def geometry_key(self, geom) -> bytes:
        """What identifies the model of ``geom`` (:attr:`key`)."""
        if self.key is not None:
            return self.key(geom)
        return np.ascontiguousarray(geom, dtype=float).tobytes()


_KERNELS: dict[type, KernelSet] = {}


def register_kernels(
    model_type: type,
    module: str,
    geometry: Callable[[Any], Any],
    *,
    key: Callable[[Any], bytes] | None = None,
    friction: str | None = None,
):
    """Declare the compiled kernels of ``model_type`` (:class:`KernelSet` says the arguments)."""
    _KERNELS[model_type] = KernelSet(module, geometry, key=key, friction=friction)


def pack_geometry(geom):
    """``geom`` as the compiled loop takes it: a float array made contiguous, a structure (a
    tuple of arrays) as it is."""
    if isinstance(geom, tuple):
        return geom
    return np.ascontiguousarray(geom, dtype=float)


def kernels_for(model: RobotModel) -> KernelSet | None:
    """The kernel set of ``model``'s exact type, or None if it has none."""
    ks = _KERNELS.get(type(model))
    if ks is not None:  # a registered type (a friction model never is)
        return ks
    from .friction import WithFriction

    if type(model) is WithFriction:
        base = kernels_for(model.base)
        if base is None:
            return None
        if base.friction is not None:
            import importlib

            mod = importlib.import_module(base.friction)
            return KernelSet(base.friction, mod.geometry, key=getattr(mod, "geometry_key", None))

        def geometry(m: Any, g: Callable[[Any], Any] = base.geometry) -> Any:
            return m.kernel_geometry(np.asarray(g(m.base), dtype=float))

        return KernelSet(base.module + "+friction", geometry, base=base.module)
    return None


def _register_builtin() -> None:
    from .planar_chain import PlanarChain
    from .two_link import TwoLinkPlanar

    register_kernels(TwoLinkPlanar, "adaptarm.models.kernels_two_link", lambda model: np.zeros(0))
    register_kernels(
        PlanarChain,
        "adaptarm.models.kernels_planar_chain",
        lambda model: np.asarray(model.geometry, float),
    )


_register_builtin()

__all__ = ["KernelSet", "register_kernels", "kernels_for", "pack_geometry"]
