"""The plant interface: the physics a controller drives.

A plant returns the joint accelerations of Eq. (4) for a state and a commanded torque,

    q'' = D(q)^-1 (A tau - C(q, q') q' - G(q) - friction),

with the TRUE input scaling A, which the controller never sees.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..models.payload import Payload


class Plant(ABC):
    """A robot's true dynamics, driven by a commanded torque.

    Attributes
    ----------
    dof : int
        Number of joints.
    input_scaling : ndarray, shape (n,)
        True A = diag(a_i) of Eq. (4) (its value at t = 0 where it changes over time).
    """

    dof: int
    input_scaling: np.ndarray
    #: a rigid payload (:class:`~adaptarm.models.payload.Payload`) attached to the last link at
    #: ``payload.at``, or None
    payload: Payload | None = None
    #: whether the compiled loop's plant arrays carry the payload change (``arrays()`` gives
    #: ``P_after`` and ``payload_at``); plants that do not run payload changes in Python only
    payload_kernels = False
    #: the time that decides the payload on a :meth:`piece` (None: each call's own t)
    _t_piece: float | None = None

    def _set_physics(self, robot, input_scaling, viscous=0.0, coulomb=0.0, armature=0.0) -> int:
        """Store the true model, A and the joint friction/armature (validated); returns n."""
        from .._checks import positive_vector
        from ..models.friction import _nonneg

        self.model = robot
        self.dof = n = robot.dof
        self.input_scaling = positive_vector("plant input_scaling", input_scaling, n)
        self.input_scaling.setflags(write=False)
        self.viscous = _nonneg("plant viscous", viscous, n)
        self.coulomb = _nonneg("plant coulomb", coulomb, n)
        self.armature = _nonneg("plant armature", armature, n)
        return n

    @abstractmethod
    def acceleration(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations q'' for state (q, q') under commanded torque ``tau``, shape (n,)."""

    def input_scaling_at(self, t: float) -> np.ndarray:
        """True A at time t (constant unless a plant models drifting actuators)."""
        return self.input_scaling

    def acceleration_of_joint_torque(
        self, t: float, q: np.ndarray, qd: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """q'' under the joint torque u the actuators already produce (u = A tau): by default
        :meth:`acceleration` of tau = A^-1 u; plants that can take u directly override this."""
        return self.acceleration(t, q, qd, np.asarray(u, float) / self.input_scaling)

    def arrays(self, kernel_model=None):
        """The plant's numbers as the compiled loop's arguments
        (:data:`~adaptarm.plants.kernels.PlantArrays`), for plants whose ``kernel_support()``
        is None, given the model whose D, C, G kernels the loop uses (their own model, or its
        rigid ``kernel_model``)."""
        raise NotImplementedError(f"{type(self).__name__} has no compiled kernels")

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times where the plant's right-hand side is not smooth (integration is split there):
        the payload's attachment time, if any."""
        return () if self.payload is None else (self.payload.at,)

    def payload_attached(self, t: float) -> bool:
        """Whether the payload is on the last link at time t (t >= ``payload.at``; on a
        :meth:`piece`, decided by the piece's midpoint)."""
        p = self.payload
        if p is None:
            return False
        return (t if self._t_piece is None else self._t_piece) >= p.at

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """The torque the actuators actually produce for a command (default: all of it)."""
        return tau

    def piece(self, a: float, b: float) -> Plant:
        """This plant on one integration interval [a, b] with no breakpoint inside; a plant
        with a step in its right-hand side returns a copy that holds the inside value there
        (:class:`~adaptarm.plants.faults.FaultyPlant`), as does a plant with a payload
        (attached on the piece when its midpoint is at or after ``payload.at``). Default:
        itself."""
        if self.payload is None:
            return self
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out._t_piece = 0.5 * (a + b)
        return out
