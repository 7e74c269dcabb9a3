"""Built-in robots from the URDFs that PyPI's ``example-robot-data`` ships (no network, no meshes).

The package installs its robot descriptions under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/``; they are located through the
installed distribution's files and loaded with :func:`adaptarm.models.urdf.from_urdf`, which reads
kinematics and inertials only (``pinocchio.buildModelFromUrdf``; no geometry, so no meshes).
"""

from __future__ import annotations

import os

from .._extras import missing, require
from ..errors import ModelError

_ROBOTS_DIR = "cmeel.prefix/share/example-robot-data/robots"

#: name -> (path below the robots folder, locked joints, one-line description)
BUILTIN_ROBOTS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "panda": (
        "panda_description/urdf/panda.urdf",
        ("panda_finger_joint1", "panda_finger_joint2"),
        "Franka Emika Panda, 7 arm joints (fingers locked), example-robot-data URDF",
    ),
    "ur5": (
        "ur_description/urdf/ur5_robot.urdf",
        (),
        "Universal Robots UR5, 6 joints, example-robot-data URDF",
    ),
    "xarm7": (
        "xarm_description/urdf/xarm7.urdf",
        (),
        "UFactory xArm7, 7 joints, example-robot-data URDF",
    ),
    "kinova": (
        "kinova_description/robots/kinova.urdf",
        (),
        "Kinova Jaco 2 (j2s6s200), 6 joints of which 3 continuous, example-robot-data URDF",
    ),
    "double-pendulum": (
        "double_pendulum_description/urdf/double_pendulum.urdf",
        (),
        "2-DoF double pendulum in a vertical plane, example-robot-data URDF",
    ),
}


def robots_directory(what: str = "the built-in URDF robots") -> str:
    """Folder of example-robot-data's robot descriptions in the installed package
    (:class:`~adaptarm._extras.MissingExtraError` naming ``what`` where it is not installed)."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise missing("urdf", what) from None
    folder = str(dist.locate_file(_ROBOTS_DIR))  # a pathlib.Path at run time
    if not os.path.isdir(folder):
        raise ModelError(f"example-robot-data is installed but has no robots folder at {folder}")
    return folder


def urdf_path(name: str) -> str:
    """Absolute path of the URDF of built-in robot ``name``."""
    try:
        rel = BUILTIN_ROBOTS[name][0]
    except KeyError:
        raise ModelError(f"unknown built-in URDF robot {name!r}") from None
    return os.path.join(robots_directory(f"robot {name!r}"), rel)


def load(name: str):
    """Build built-in robot ``name`` (a cached :class:`~adaptarm.models.urdf.UrdfRobot`)."""
    from .urdf import _named, from_urdf

    path = urdf_path(name)  # ModelError for an unknown name
    require("pinocchio", "urdf", f"robot {name!r}")
    _, locked, desc = BUILTIN_ROBOTS[name]
    robot = from_urdf(path, locked_joints=locked)
    return _named(robot, name, desc)


def factory(name: str):
    """A zero-argument constructor of built-in robot ``name`` (imports Pinocchio when called)."""

    def build():
        return load(name)

    build.__name__ = f"load_{name.replace('-', '_')}"
    return build


__all__ = ["BUILTIN_ROBOTS", "robots_directory", "urdf_path", "load", "factory"]
