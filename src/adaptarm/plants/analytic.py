"""Plant from a model's own closed-form D, C, G (the paper's simulation, Eq. 4)."""

from __future__ import annotations

import numpy as np

from ..control.gains import positive_vector
from ..models.base import RobotModel
from ..models.friction import DEFAULT_COULOMB_SMOOTHING, WithFriction
from . import kernels as K
from .base import Plant


class AnalyticPlant(Plant):
    """q'' = D^-1 (A tau - C q' - G), Eq. (4), from a :class:`RobotModel`.

    Parameters
    ----------
    model : RobotModel
        The true robot (its ``parameters`` are the true P). A
        :class:`~adaptarm.models.friction.WithFriction` model adds its armature to D and its
        friction torques to the bias.
    input_scaling : array_like, shape (n,)
        True diagonal A > 0.
    """

    #: the compiled loop runs this plant for a model with compiled kernels (``kernel_model``)
    has_kernels = True

    def __init__(self, model: RobotModel, input_scaling):
        self.model = model
        self.dof = model.dof
        self.input_scaling = positive_vector("plant input_scaling", input_scaling, model.dof)
        self.input_scaling.setflags(write=False)

    @property
    def kernel_model(self) -> RobotModel:
        """The rigid-body model whose D, C, G kernels the compiled loop uses (without the
        friction columns of a WithFriction model)."""
        return self.model.base if isinstance(self.model, WithFriction) else self.model

    def arrays(self) -> dict:
        """P (of :attr:`kernel_model`), the actuators as constant A (the arguments of
        :func:`~adaptarm.plants.kernels.actuator_torque` with every fault off), armature and
        friction (zeros without), for the compiled loop."""
        n, m = self.dof, self.model
        fric = isinstance(m, WithFriction)
        c = np.ascontiguousarray
        return dict(
            P=c(self.kernel_model.parameters, dtype=float),
            A0=c(self.input_scaling, dtype=float), torque_limit=np.zeros(0),
            a_kind=K.A_CONSTANT, a_at=0.0, a_to=c(self.input_scaling, dtype=float),
            a_duration=0.0, d_kind=K.D_NONE, d_amplitude=np.zeros(n), d_omega=0.0,
            friction=fric,
            armature=c(m.armature, dtype=float) if fric else np.zeros(n),
            viscous=c(m.viscous, dtype=float) if fric else np.zeros(n),
            coulomb=c(m.coulomb, dtype=float) if fric else np.zeros(n),
            coulomb_smoothing=m.coulomb_smoothing if fric else DEFAULT_COULOMB_SMOOTHING,
        )

    def acceleration_of_joint_torque(self, t, q, qd, u):
        """q'' = D^-1 (u - C q' - G), Eq. (4) for the joint torque u = A tau."""
        return np.linalg.solve(self.model.mass_matrix(q), u - self.model.bias(q, qd))

    def acceleration(self, t, q, qd, tau):
        return self.acceleration_of_joint_torque(t, q, qd, self.input_scaling_at(t) * tau)
