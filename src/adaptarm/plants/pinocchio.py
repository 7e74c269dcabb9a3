"""Plant from a URDF robot's own rigid-body dynamics: Pinocchio's articulated-body algorithm."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..models.friction import DEFAULT_COULOMB_SMOOTHING, coulomb_law
from .base import Plant


class PinocchioPlant(Plant):
    r"""q'' from Pinocchio's ABA with input scaling, friction and armature.

    .. math:: (D(q) + \mathrm{diag}\,I_a)\ddot q + C(q, \dot q)\dot q + G(q)
              = A\tau - F_v\dot q - F_c\tanh(\dot q/\varepsilon)

    The armature is Pinocchio's own ``model.armature`` (used by ``aba``); friction is the law of
    :mod:`adaptarm.models.friction`. q holds one coordinate per joint (a continuous joint's
    angle); the robot's ``coordinates`` map it to Pinocchio's configuration vector.

    Parameters
    ----------
    robot : UrdfRobot
        The true robot (its ``pin_model`` holds the true inertias).
    input_scaling : array_like, shape (n,)
        True diagonal A > 0.
    viscous, coulomb, armature : array_like, shape (n,), default 0
        F_v, F_c, I_a per joint.
    coulomb_smoothing : float
        epsilon of the tanh Coulomb law, rad/s.
    payload : Payload, optional
        A rigid payload added to the last body's inertia at ``payload.at``
        (:func:`adaptarm.models.payload.pin_inertia`).
    """

    def __init__(self, robot, input_scaling, *, viscous=0.0, coulomb=0.0, armature=0.0,
                 coulomb_smoothing: float = DEFAULT_COULOMB_SMOOTHING, payload=None):
        base = getattr(robot, "base", robot)
        if not hasattr(base, "pin_model"):
            raise ModelError(
                f"the pinocchio plant needs a URDF robot, got {type(base).__name__} "
                "(use engine 'analytic' or 'mujoco')"
            )
        from .._extras import require

        pin = require("pinocchio", "urdf", "plant engine 'pinocchio'")

        n = self._set_physics(robot, input_scaling, viscous, coulomb, armature)
        self.coulomb_smoothing = float(coulomb_smoothing)
        self._pin = pin
        self.pin_model = pin.Model(base.pin_model)  # own copy: the armature is set on it
        self.pin_model.armature = np.array(self.armature, dtype=float)
        self._data = self.pin_model.createData()
        self._configuration = base.coordinates  # q -> Pinocchio's configuration vector
        self.payload = payload
        self.pin_model_after = self._data_after = None
        if payload is not None:  # the same robot with the payload in its last body
            from ..models.payload import pin_inertia

            self.pin_model_after = pin.Model(self.pin_model)
            j = self.pin_model_after.njoints - 1
            self.pin_model_after.inertias[j] = self.pin_model_after.inertias[j] + pin_inertia(payload)
            self._data_after = self.pin_model_after.createData()

    def __reduce__(self):
        """Pickle as the constructor call (the engine's buffers are rebuilt), e.g. for Dask."""
        return (_rebuild, (PinocchioPlant, self.model, self.input_scaling.copy(),
                           dict(viscous=self.viscous.copy(), coulomb=self.coulomb.copy(),
                                armature=self.armature.copy(), coulomb_smoothing=self.coulomb_smoothing,
                                payload=self.payload)))

    def acceleration(self, t, q, qd, tau):
        qd = np.asarray(qd, float)
        u = self.input_scaling_at(t) * tau - self.viscous * qd
        if np.any(self.coulomb):
            u = u - self.coulomb * coulomb_law(qd, self.coulomb_smoothing)
        if self.payload_attached(t):
            return self._pin.aba(self.pin_model_after, self._data_after, self._configuration(q),
                                 qd, u).copy()
        return self._pin.aba(self.pin_model, self._data, self._configuration(q), qd, u).copy()


def _rebuild(cls, model, input_scaling, kwargs):
    return cls(model, input_scaling, **kwargs)

