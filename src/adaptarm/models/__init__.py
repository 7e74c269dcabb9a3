"""Robot models: what a robot *is* (structure and true parameters), behind one interface.

Use :func:`get_model` to build a built-in robot by name and :func:`available_models` to list
them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ..errors import ModelError
from .base import RobotModel
from .planar_chain import PlanarChain
from .two_link import PAPER_PARAMETERS, TwoLinkPlanar

if TYPE_CHECKING:
    from .urdf import UrdfRobot

#: name -> (constructor, one-line description)
_REGISTRY: dict[str, tuple[Callable[[], RobotModel], str]] = {
    "two-link-paper": (
        TwoLinkPlanar.paper,
        "planar two-link arm of the paper's Section 4 (Table 1), analytic",
    ),
    "planar-3link": (
        lambda: PlanarChain.example(3),
        "planar three-link chain in a vertical plane (example link data), analytic",
    ),
}


def _register_builtin_urdf_robots() -> None:
    # lazy: the factories import Pinocchio only when a robot is built
    from .robots import BUILTIN_ROBOTS, factory

    for _name, (_, _, _desc) in BUILTIN_ROBOTS.items():
        _REGISTRY[_name] = (factory(_name), _desc)


_register_builtin_urdf_robots()


def register_model(name: str, factory: Callable[[], RobotModel], description: str) -> None:
    """Add a built-in robot under ``name``."""
    _REGISTRY[name] = (factory, description)


def available_models() -> dict[str, str]:
    """Names of the built-in robots and a one-line description of each."""
    return {name: desc for name, (_, desc) in _REGISTRY.items()}


def model_of(robot: Mapping[str, Any]) -> RobotModel:
    """The robot model of a validated ``[robot]`` table: ``{"model": name}`` (a built-in
    robot, :func:`get_model`) or ``{"urdf": path, "locked_joints": ..., "base_parameters":
    ..., "balance_inertia": ...}`` (:func:`from_urdf`)."""
    if "urdf" in robot:
        locked = robot.get("locked_joints", ())
        return from_urdf(
            robot["urdf"],
            locked_joints=(dict(locked) if isinstance(locked, Mapping) else tuple(locked)),
            base_parameters=robot.get("base_parameters", True),
            balance_inertia=robot.get("balance_inertia", False),
        )
    return get_model(robot["model"])


def get_model(name: str) -> RobotModel:
    """Build the built-in robot ``name`` (see :func:`available_models`)."""
    try:
        factory, _ = _REGISTRY[name]
    except KeyError:
        known = ", ".join(sorted(_REGISTRY))
        raise ModelError(f"unknown robot model {name!r} (known: {known})") from None
    return factory()


def from_urdf(
    path: str | os.PathLike[str],
    *,
    locked_joints: Iterable[str] = (),
    base_parameters: bool = True,
    balance_inertia: bool = False,
    mimic: str = "refuse",
) -> UrdfRobot:
    """Robot model of a URDF file (see :func:`adaptarm.models.urdf.from_urdf`)."""
    from .urdf import from_urdf as _from_urdf

    return _from_urdf(
        path,
        locked_joints=locked_joints,
        base_parameters=base_parameters,
        balance_inertia=balance_inertia,
        mimic=mimic,
    )


__all__ = [
    "from_urdf",
    "RobotModel",
    "TwoLinkPlanar",
    "PlanarChain",
    "PAPER_PARAMETERS",
    "get_model",
    "model_of",
    "available_models",
    "register_model",
]
