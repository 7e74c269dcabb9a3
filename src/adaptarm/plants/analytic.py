"""Plant from a model's own closed-form D, C, G (the paper's simulation, Eq. 4)."""

from __future__ import annotations

import numpy as np

from .._checks import positive_vector
from ..models.base import RobotModel
from .base import Plant



class AnalyticPlant(Plant):
    """q'' = D^-1 (A tau - C q' - G), Eq. (4), from a :class:`RobotModel`.

    Parameters
    ----------
    model : RobotModel
        The true robot (its ``parameters`` are the true P).
    input_scaling : array_like, shape (n,)
        True diagonal A > 0.
    """

    def __init__(self, model: RobotModel, input_scaling):
        self.model = model
        self.dof = model.dof
        self.input_scaling = positive_vector("plant input_scaling", input_scaling, model.dof)
        self.input_scaling.setflags(write=False)

    def kernel_support(self) -> str | None:
        """None: the compiled loop's plant kernels are exactly Eq. (4) of a model with
        registered kernels (:func:`adaptarm.simulation.capability.supports` checks the model);
        a subclass with its own physics is not."""
        if type(self).acceleration is not AnalyticPlant.acceleration:
            return f"plant {type(self).__name__} has no compiled kernels"
        return None

    def acceleration(self, t, q, qd, tau):
        D = self.model.mass_matrix(q)
        rhs = self.input_scaling_at(t) * tau - self.model.bias(q, qd)
        return np.linalg.solve(D, rhs)
