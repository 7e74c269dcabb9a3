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

    def __init__(
        self,
        robot,
        input_scaling,
        *,
        viscous=0.0,
        coulomb=0.0,
        armature=0.0,
        coulomb_smoothing: float = DEFAULT_COULOMB_SMOOTHING,
        payload=None,
    ):
        base = getattr(robot, "base", robot)
        if not hasattr(base, "pin_model"):
            raise ModelError(
                f"the pinocchio plant needs a URDF robot, got {type(base).__name__} "
                "(use engine 'analytic' or 'mujoco')"
            )
        from .._extras import require

        pin = require("pinocchio", "urdf", "plant engine 'pinocchio'")

        self._set_physics(robot, input_scaling, viscous, coulomb, armature)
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
            inertias = self.pin_model_after.inertias
            inertias[j] = inertias[j] + pin_inertia(payload)
            self._data_after = self.pin_model_after.createData()

    def __reduce__(self):
        """Pickle as the constructor call (the engine's buffers are rebuilt), e.g. for Dask."""
        return (
            _rebuild,
            (
                PinocchioPlant,
                self.model,
                self.input_scaling.copy(),
                dict(
                    viscous=self.viscous.copy(),
                    coulomb=self.coulomb.copy(),
                    armature=self.armature.copy(),
                    coulomb_smoothing=self.coulomb_smoothing,
                    payload=self.payload,
                ),
            ),
        )

    @property
    def kernel_model(self):
        """The rigid URDF robot whose D, C, G kernels the compiled loop uses
        (:mod:`adaptarm.models.kernels_urdf`: the Featherstone recursions of its Pinocchio
        model, so the compiled plant is this plant's physics, with ABA's q'' from CRBA, RNEA
        and a Cholesky solve)."""
        return getattr(self.model, "base", self.model)

    @property
    def friction_model(self):
        """This plant's physics as a model with friction columns
        (:class:`~adaptarm.models.friction.WithFriction` of :attr:`kernel_model` with this
        plant's F_v, F_c, I_a and epsilon): the model whose kernels the compiled loop uses
        where the controller's model has friction columns."""
        fm = getattr(self, "_friction_model", None)
        if fm is None:
            from ..models.friction import WithFriction

            fm = self._friction_model = WithFriction(
                self.kernel_model,
                viscous=self.viscous,
                coulomb=self.coulomb,
                armature=self.armature,
                coulomb_smoothing=self.coulomb_smoothing,
            )
        return fm

    #: the compiled loop switches to the payload's P' and inertias at payload.at (arrays())
    payload_kernels = True

    def kernel_support(self) -> str | None:
        """None: the compiled loop's URDF kernels are exactly this plant's q'' (Eq. 4 with
        A, friction and armature; tests/test_urdf_kernels.py holds them to Pinocchio), which
        :func:`adaptarm.jit.capability.supports` pairs with the controller's kernels;
        a subclass with its own physics is not."""
        if type(self).acceleration is not PinocchioPlant.acceleration:
            return f"plant {type(self).__name__} has no compiled kernels"
        return None

    def arrays(self, kernel_model=None):
        """The plant for the compiled loop (:data:`~adaptarm.plants.kernels.PlantArrays`):
        constant A, and the friction and armature either as the P of ``kernel_model`` where
        that is :attr:`friction_model` (the controller's model has friction columns), or as
        the plant's own friction arrays [I_a,i, F_v,i, F_c,i] (row i at columns 3i..3i+2)
        over the rigid :attr:`kernel_model`. P is the robot's true parameter vector (the
        URDF kernels read the inertias themselves, :mod:`adaptarm.models.kernels_urdf`)."""
        from . import kernels as K

        if kernel_model is not None and kernel_model is getattr(self, "_friction_model", None):
            return K.plant_arrays(
                kernel_model.parameters, self.input_scaling, **self._change(kernel_model)
            )
        P = self.kernel_model.parameters
        change = self._change(self.kernel_model)
        if not (np.any(self.viscous) or np.any(self.coulomb) or np.any(self.armature)):
            return K.plant_arrays(P, self.input_scaling, **change)
        n = self.dof
        fric = np.column_stack((self.armature, self.viscous, self.coulomb)).ravel()
        return K.plant_arrays(
            P,
            self.input_scaling,
            fric_P=fric,
            fric_cols=np.arange(3 * n).reshape(n, 3),
            coulomb_smoothing=self.coulomb_smoothing,
            **change,
        )

    def _change(self, kernel_model) -> dict:
        """The payload change of the compiled loop's plant arrays: P' of ``kernel_model`` with
        the payload, from ``payload.at`` on (none without a payload). The bodies' inertias
        after it reach the loop's URDF kernels in their own geometry (``geom_after``)."""
        if self.payload is None:
            return {}
        from ..models.payload import with_payload

        return dict(
            P_after=with_payload(kernel_model, self.payload).parameters,
            payload_at=self.payload.at,
        )

    def acceleration(self, t, q, qd, tau):
        qd = np.asarray(qd, float)
        u = self.input_scaling_at(t) * tau - self.viscous * qd
        if np.any(self.coulomb):
            u = u - self.coulomb * coulomb_law(qd, self.coulomb_smoothing)
        if self.payload_attached(t):
            return self._pin.aba(
                self.pin_model_after, self._data_after, self._configuration(q), qd, u
            ).copy()
        return self._pin.aba(self.pin_model, self._data, self._configuration(q), qd, u).copy()


def _rebuild(cls, model, input_scaling, kwargs):
    return cls(model, input_scaling, **kwargs)
