"""Plant from a model's own closed-form D, C, G (the paper's simulation, Eq. 4)."""

from __future__ import annotations

from .._checks import positive_vector
from ..models.base import RobotModel
from ..models.friction import WithFriction
from ..models.payload import with_payload
from . import kernels as K
from .base import Plant
from .dynamics import acceleration as solve_acceleration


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
    payload : Payload, optional
        A rigid payload attached to the last link at ``payload.at``: from then on the plant is
        the model with the payload (:func:`adaptarm.models.payload.with_payload`, true P').
    """

    payload_kernels = True  # the compiled loop switches its P at payload.at (arrays())

    def __init__(self, model: RobotModel, input_scaling, payload=None):
        self.model = model
        self.dof = model.dof
        self.input_scaling = positive_vector("plant input_scaling", input_scaling, model.dof)
        self.input_scaling.setflags(write=False)
        self.payload = payload
        #: the true model once the payload is attached (None without a payload)
        self.model_after: RobotModel | None = (
            None if payload is None else with_payload(model, payload)
        )

    def model_at(self, t: float) -> RobotModel:
        """The true model at time t: with the payload from ``payload.at`` on."""
        after = self.model_after
        return after if after is not None and self.payload_attached(t) else self.model

    @property
    def kernel_model(self) -> RobotModel:
        """The rigid-body model whose D, C, G kernels the compiled loop uses (without the
        friction columns of a WithFriction model)."""
        return self.model.base if isinstance(self.model, WithFriction) else self.model

    def arrays(self, kernel_model: RobotModel | None = None) -> K.PlantArrays:
        """The plant for the compiled loop whose D, C, G kernels are those of ``kernel_model``
        (default the plant's own model): its true P, the actuators as a constant A (every
        fault off), and, where ``kernel_model`` is the rigid base of a friction model, that
        model's P and friction columns for the friction kernels."""
        m, after, payload = self.model, self.model_after, self.payload
        change = {}
        if kernel_model is None or kernel_model is m or not isinstance(m, WithFriction):
            if after is not None and payload is not None:  # both or neither
                change = dict(P_after=after.parameters, payload_at=payload.at)
            return K.plant_arrays(m.parameters, self.input_scaling, **change)
        if after is not None and payload is not None:  # the payload changes the rigid part
            assert isinstance(after, WithFriction)  # with_payload keeps the friction columns
            change = dict(P_after=after.base.parameters, payload_at=payload.at)
        return K.plant_arrays(
            m.base.parameters,
            self.input_scaling,
            fric_P=m.parameters,
            fric_cols=m._fric_cols,
            coulomb_smoothing=m.coulomb_smoothing,
            **change,
        )

    def acceleration_of_joint_torque(self, t, q, qd, u):
        """q'' = D^-1 (u - C q' - G), Eq. (4) for the joint torque u = A tau (the model with
        the payload from ``payload.at`` on), by the plant kernel
        :func:`adaptarm.plants.dynamics.acceleration` (the compiled loop's solve).

        Raises
        ------
        numpy.linalg.LinAlgError
            If D(q) is not positive definite.
        """
        m = self.model_at(t)
        return solve_acceleration(m.mass_matrix(q), m.bias(q, qd), u)

    def kernel_support(self) -> str | None:
        """None: the compiled loop's plant kernels are exactly Eq. (4) of a model with
        registered kernels (:func:`adaptarm.jit.capability.supports` checks
        :attr:`kernel_model`), with the friction and armature of a WithFriction model;
        a subclass with its own physics is not."""
        cls = type(self)
        if (
            cls.acceleration is not AnalyticPlant.acceleration
            or cls.acceleration_of_joint_torque is not AnalyticPlant.acceleration_of_joint_torque
        ):
            return f"plant {type(self).__name__} has no compiled kernels"
        return None

    def acceleration(self, t, q, qd, tau):
        return self.acceleration_of_joint_torque(t, q, qd, self.input_scaling_at(t) * tau)
