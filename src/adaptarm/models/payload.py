r"""A rigid payload attached to a robot's last link, and the true parameters it gives.

A payload is a rigid body: mass m, centre of mass c (in the last link's frame) and rotational
inertia I_c about its centre of mass (link axes). Attached to the last link it adds its ten
inertial parameters, at the link frame's origin,

.. math:: \delta\pi = [m,\; m c,\; \mathrm{vech}(I_c + m (c^T c\, E - c c^T))]

(Pinocchio's order ``m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``), to that body's. The left
side of Eq. (5) is linear in the inertial parameters (Property 3), so the row-decoupled P of
Eq. (7) changes by a linear image of delta pi: P' = P + dP. Each model says how:

- the analytic models derive dP from their own parameterisation
  (:meth:`~adaptarm.models.two_link.TwoLinkPlanar.payload_parameters`,
  :meth:`~adaptarm.models.planar_chain.PlanarChain.payload_parameters`, the friction wrapper
  keeps its friction columns);
- a URDF robot adds delta pi to the last body's inertia in its Pinocchio model, and the row
  base parameters of that model are P' (:func:`urdf_with_payload`: the base-parameter
  reduction depends on the kinematics only, so it maps the new pi through the same columns).

:func:`with_payload` gives the model with the payload attached (its D, C, G and P'),
:func:`payload_parameters` its P'.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

#: largest magnitude of a payload's inertial parameters (m in kg, m c in kg m, inertia in
#: kg m^2): far beyond any real payload, and small enough that the dynamics built from them
#: (products and squares of parameters) stay finite
PAYLOAD_LIMIT = 1e12


def _inertia_matrix(inertia) -> np.ndarray:
    """3x3 from a 3x3 nested list or 6 numbers ``[ixx, ixy, ixz, iyy, iyz, izz]`` (URDF's
    order); None is a point mass (zero)."""
    if inertia is None:
        return np.zeros((3, 3))
    a = np.array(inertia, dtype=float)
    if a.shape == (6,):
        ixx, ixy, ixz, iyy, iyz, izz = a
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if a.shape != (3, 3):
        raise ModelError(
            f"payload inertia: must be 3x3 or 6 numbers [ixx, ixy, ixz, iyy, iyz, "
            f"izz], got shape {a.shape}"
        )
    return a


@dataclass(frozen=True)
class Payload:
    """A rigid payload attached to the last link at time ``at``.

    Parameters
    ----------
    mass : float
        m > 0, kg, at most ``PAYLOAD_LIMIT``.
    com : sequence of 3 floats
        Centre of mass in the last link's frame, m (planar arms: x along the link, y across it
        in the plane of motion, z out of the plane); m |c| and m |c|^2 at most
        ``PAYLOAD_LIMIT``.
    inertia : 3x3 or 6 numbers, optional
        Rotational inertia about the payload's centre of mass, link axes, kg m^2: symmetric
        positive definite with principal moments obeying the triangle inequality, entries at
        most ``PAYLOAD_LIMIT`` in magnitude; 6 numbers are ``[ixx, ixy, ixz, iyy, iyz, izz]``.
        Default: a point mass (zero).
    at : float
        Time it is attached, s (>= 0).
    """

    mass: float
    com: tuple
    inertia: tuple = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    at: float = 0.0

    def __post_init__(self):
        m = self.mass
        if (
            isinstance(m, bool)
            or not isinstance(m, (int, float, np.number))
            or not math.isfinite(m)
        ):
            raise ModelError(f"payload mass: must be a finite number, got {m!r}")
        if m <= 0:
            raise ModelError(f"payload mass: must be positive, got {m}")
        if m > PAYLOAD_LIMIT:
            raise ModelError(f"payload mass: must be at most {PAYLOAD_LIMIT:g} kg, got {m}")
        com = np.array(self.com, dtype=float).reshape(-1)
        if com.shape != (3,):
            raise ModelError(f"payload com: must have 3 entries (x, y, z), got {com.size}")
        if not np.all(np.isfinite(com)):
            raise ModelError(f"payload com: must be finite, got {com.tolist()}")
        # m |c| and m |c|^2 in Python floats: an overflow is inf, without a RuntimeWarning
        c2 = sum(x * x for x in com.tolist())
        if float(m) * math.sqrt(c2) > PAYLOAD_LIMIT or float(m) * c2 > PAYLOAD_LIMIT:
            raise ModelError(
                f"payload com: puts m |c| or m |c|^2 of the payload beyond {PAYLOAD_LIMIT:g} "
                f"(kg m, kg m^2), got {com.tolist()} with mass {m}"
            )
        inertia = _inertia_matrix(self.inertia)
        if not np.all(np.isfinite(inertia)):
            raise ModelError("payload inertia: must be finite")
        if float(np.abs(inertia).max()) > PAYLOAD_LIMIT:
            raise ModelError(
                f"payload inertia: entries must be at most {PAYLOAD_LIMIT:g} kg m^2 "
                f"in magnitude, got {inertia.tolist()}"
            )
        scale = max(1.0, float(np.abs(inertia).max()))
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
            raise ModelError("payload inertia: must be symmetric")
        if np.any(inertia):  # a point mass is the default; a given inertia must be physical
            eig = np.linalg.eigvalsh(inertia)
            if eig.min() <= 0:
                raise ModelError(
                    f"payload inertia: must be positive definite (principal moments "
                    f"{np.round(eig, 12).tolist()})"
                )
            if 2 * eig.max() > eig.sum() * (1 + 1e-12):
                raise ModelError(
                    f"payload inertia: violates the triangle inequality of its "
                    f"principal moments {np.round(eig, 12).tolist()}"
                )
        at = self.at
        if (
            isinstance(at, bool)
            or not isinstance(at, (int, float, np.number))
            or not (math.isfinite(at) and at >= 0)
        ):
            raise ModelError(f"payload at: must be a finite time >= 0, got {at!r}")
        object.__setattr__(self, "mass", float(m))
        object.__setattr__(self, "com", tuple(float(x) for x in com))
        object.__setattr__(self, "inertia", tuple(tuple(float(x) for x in row) for row in inertia))
        object.__setattr__(self, "at", float(at))

    @property
    def inertia_matrix(self) -> np.ndarray:
        """I_c, 3x3, about the payload's centre of mass."""
        return np.array(self.inertia)

    @property
    def inertia_at_origin(self) -> np.ndarray:
        """I_o = I_c + m (c^T c E - c c^T): the rotational inertia about the link frame's origin."""
        c = np.array(self.com)
        return self.inertia_matrix + self.mass * (float(c @ c) * np.eye(3) - np.outer(c, c))

    def dynamic_parameters(self) -> np.ndarray:
        """delta pi: the payload's 10 inertial parameters at the link frame's origin, in
        Pinocchio's order ``m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``."""
        m, c, I = self.mass, np.array(self.com), self.inertia_at_origin
        return np.array([m, *(m * c), I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])

    def planar(self, what: str) -> tuple[float, float, float]:
        """(m, m c_x, I_zz at the origin) of a payload on a planar arm, whose parameters have no
        centre of mass off the link's axis (so c_y must be 0; c_z and the inertia's other
        entries do not enter motion in the plane)."""
        if self.com[1] != 0.0:
            raise ModelError(
                f"payload com[1]: must be 0 for {what} (its parameters have no centre of mass "
                f"off the link's axis), got {self.com[1]}"
            )
        pi = self.dynamic_parameters()
        return float(pi[0]), float(pi[1]), float(pi[9])


def pin_inertia(payload: Payload):
    """The payload as a ``pinocchio.Inertia`` in the last link's (joint) frame."""
    import pinocchio as pin

    return pin.Inertia(payload.mass, np.array(payload.com), payload.inertia_matrix)


def urdf_with_payload(robot, payload: Payload):
    """A URDF robot with the payload added to the inertia of its last body (the body moved by
    the last joint of q): a new :class:`~adaptarm.models.urdf.UrdfRobot` on a copy of the
    Pinocchio model, whose row base parameters are P' (same columns, same reduction)."""
    import pinocchio as pin

    from .urdf import UrdfRobot

    model = pin.Model(robot.pin_model)
    j = model.njoints - 1
    model.inertias[j] = model.inertias[j] + pin_inertia(payload)
    out = UrdfRobot(
        model,
        source=robot.source,
        locked_joints=robot._locked_spec(),
        base_parameters=robot.base_parameters,
        name=robot.name,
        description=getattr(robot, "description", ""),
        balance_inertia=getattr(robot, "balance_inertia", False),
    )
    if out.parameter_names != robot.parameter_names:  # the reduction depends on kinematics only
        raise ModelError(f"{robot.name}: the payload changed the robot's base parameters")
    return out


@functools.lru_cache(maxsize=32)
def with_payload(model, payload: Payload):
    """The model with ``payload`` attached to its last link (same layout of P, parameters P').

    Raises
    ------
    ModelError
        For a model that cannot carry a payload (an analytic model without the link data it
        needs, a planar arm with a centre of mass off the link's axis).
    """
    from .friction import WithFriction

    if isinstance(model, WithFriction):  # the base model carries it, the friction is unchanged
        return WithFriction(
            with_payload(model.base, payload),
            viscous=model.viscous,
            coulomb=model.coulomb,
            armature=model.armature,
            coulomb_smoothing=model.coulomb_smoothing,
        )
    own = getattr(type(model), "with_payload", None)
    if own is not None:
        return own(model, payload)
    if hasattr(model, "pin_model"):
        return urdf_with_payload(model, payload)
    raise ModelError(f"robot model {type(model).__name__} cannot carry a payload")


def payload_parameters(model, payload: Payload) -> np.ndarray:
    """P' = P + dP of ``model`` with ``payload`` on its last link (row-decoupled, Eq. 7); for
    a model with friction columns, the base model's P' in its columns and the friction columns
    unchanged."""
    from .friction import WithFriction

    if isinstance(model, WithFriction):
        P = np.array(model.parameters, dtype=float)
        P[model._base_cols] = payload_parameters(model.base, payload)
        return P
    own = getattr(type(model), "payload_parameters", None)
    if own is not None:
        return own(model, payload)
    return np.asarray(with_payload(model, payload).parameters, float)


__all__ = ["Payload", "with_payload", "payload_parameters", "urdf_with_payload", "pin_inertia"]
