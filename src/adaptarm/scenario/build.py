"""Building the objects of a run from a validated scenario: the robot model, the plant (with its
faults and sensor), the controller and the desired trajectory.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ModelError, ScenarioError

if TYPE_CHECKING:  # (for annotations only: core imports this module)
    from ..plants.base import Plant
    from .core import Scenario


def build_model(robot: Mapping[str, Any]):
    """The robot model of a validated ``[robot]`` section
    (:func:`adaptarm.models.model_of`)."""
    from ..models import model_of

    return model_of(robot)


def build_payload(spec: Mapping[str, Any] | None):
    """The :class:`~adaptarm.models.payload.Payload` of a validated ``plant.payload`` (or None)."""
    if spec is None:
        return None
    from ..models.payload import Payload

    return Payload(spec["mass"], tuple(spec["com"]), spec["inertia"], at=spec["at"])


def friction_model(model, plant: Mapping[str, Any]):
    """``model`` with the friction and armature columns of a validated ``[plant]`` section."""
    from ..models.friction import WithFriction

    return WithFriction(
        model,
        viscous=plant["viscous"],
        coulomb=plant["coulomb"],
        armature=plant["armature"],
        coulomb_smoothing=plant["coulomb_smoothing"],
    )


def _sensor_in_use(plant: Mapping[str, Any]) -> str | None:
    """The first sensor key that is switched on, or None."""
    if plant.get("noise") is not None:
        return "noise"
    if plant.get("encoder_counts") is not None:
        return "encoder_counts"
    if plant.get("velocity", "measured") != "measured":
        return "velocity"
    if plant.get("delay_samples", 0):
        return "delay_samples"
    return None


def build_filter(spec: Mapping[str, Any], n: int):
    """The ErrorFilter H(s) of a validated filter table."""
    from ..control.filters import ErrorFilter

    return ErrorFilter.from_table(spec, n)


def build_controller(ctrl: Mapping[str, Any], model, *, torque_limit=None, filter=None):
    """The controller of a validated ``[controller]`` section (``torque_limit``: the plant's,
    for anti-windup; ``filter``: the ErrorFilter of ``ctrl["filter"]`` where already built),
    built by the law's entry of :data:`adaptarm.control.catalogue.CATALOGUE`."""
    from ..control.catalogue import CATALOGUE

    filt = build_filter(ctrl["filter"], model.dof) if filter is None else filter
    entry = CATALOGUE.get(ctrl["law"])
    if entry is None:  # a law of the Law interface, by its origin
        from ..control.catalogue import initial_estimates
        from ..control.law import law_class

        cls = law_class(ctrl["law"])
        A_hat, P_hat0 = initial_estimates(ctrl, model)
        return cls(model, A_hat=A_hat, filter=filt, P_hat0=P_hat0, **{k: ctrl[k] for k in cls.keys})
    return entry.build(ctrl, model, filter=filt, torque_limit=torque_limit)


def build_trajectory(traj: Mapping[str, Any]):
    """The trajectory of a validated ``[trajectory]`` section."""
    from ..trajectories import Cubic, Sines, Waypoints

    if traj["kind"] == "cubic":
        return Cubic(traj["q0"], traj["qf"], traj["tf"])
    if traj["kind"] == "waypoints":
        return Waypoints(traj["q0"], traj["points"], traj["durations"], traj["dwell"])
    return Sines(traj["offset"], traj["amplitude"], traj["frequency"])


@dataclass
class RunObjects:
    """Everything one run needs, built from a Scenario."""

    model: Any  # the controller's model (with friction columns where asked): true P, V
    plant: Any
    controller: Any
    trajectory: Any


def _nonzero(v) -> bool:
    """Whether a validated number or list of numbers has an entry other than 0."""
    if type(v) is float or type(v) is int:
        return v != 0
    if type(v) is list and all(type(x) is float or type(x) is int for x in v):
        return any(x != 0 for x in v)
    return bool(np.any(np.asarray(v) != 0))


def build_plant(scn: Scenario, model):
    """The plant of a validated scenario."""
    from ..plants import AnalyticPlant
    from ..plants.faults import Disturbance, FaultyPlant, InputScalingChange

    plant = scn["plant"]
    engine = plant.get("engine", "analytic")
    fric = {k: plant.get(k, 0.0) for k in ("viscous", "coulomb", "armature")}
    payload = build_payload(plant.get("payload"))
    if engine == "mujoco":
        from ..plants.mujoco import MujocoPlant

        base: Plant = MujocoPlant(model, plant["input_scaling"], **fric, payload=payload)
    elif engine == "pinocchio":
        from ..plants.pinocchio import PinocchioPlant

        base = PinocchioPlant(
            model,
            plant["input_scaling"],
            **fric,
            coulomb_smoothing=plant["coulomb_smoothing"],
            payload=payload,
        )
    else:
        if any(_nonzero(v) for v in fric.values()):
            model = friction_model(model, plant)
        base = AnalyticPlant(model, plant["input_scaling"], payload=payload)
    dist, change = plant.get("disturbance"), plant.get("input_scaling_change")
    limit = torque_limit_of(scn)
    if limit is None and dist is None and change is None:
        return base
    return FaultyPlant(
        base,
        torque_limit=limit,
        disturbance=None
        if dist is None
        else Disturbance(dist["kind"], dist["amplitude"], dist.get("frequency")),
        input_scaling_change=None
        if change is None
        else InputScalingChange(change["kind"], change["at"], change["to"], change.get("duration")),
    )


def torque_limit_of(scn: Scenario) -> np.ndarray | None:
    """The actuators' limits |tau_i| <= limit_i of a validated scenario (N m or N), or None.

    ``plant.torque_limit`` where given (``"none"``: no limit); by default the robot's own,
    ``model.torque_limits`` (a URDF's ``<limit effort>``, inf for a joint whose effort is 0 or
    missing), as its position limits are the real-time controller's default ``q_bounds``. The
    plant saturates tau to it and :meth:`adaptarm.realtime.Controller.from_scenario` clips to it.
    """
    value = scn["plant"].get("torque_limit")
    if isinstance(value, str):  # "none"
        return None
    if value is None:
        value = getattr(scn.model(), "torque_limits", None)
    return None if value is None else np.array(value, dtype=float)


def build_sensor(scn: Scenario):
    """The measurement model of a sampled scenario, or None if every sensor fault is off."""
    from ..plants.faults import Sensor

    plant, sim = scn["plant"], scn["simulation"]
    if sim["mode"] != "sampled" or _sensor_in_use(plant) is None:
        return None
    nz = plant.get("noise") or {"position": 0.0, "velocity": 0.0, "seed": 0}
    return Sensor(
        scn.model().dof,
        1.0 / sim["rate_hz"],
        position_noise=nz["position"],
        velocity_noise=nz["velocity"],
        seed=nz["seed"],
        encoder_counts=plant["encoder_counts"],
        velocity=plant["velocity"],
        delay_samples=plant["delay_samples"],
    )


def build(scn: Scenario) -> RunObjects:
    """Model, plant, controller and trajectory of a validated scenario."""
    model = scn.model()
    # the controller that validation built (same section, model and, without anti-windup,
    # no torque limit in it), taken by the first build only: each build has its own objects
    validated = scn._cache.pop("controller", None)
    try:
        if validated is not None:
            cmodel, controller = validated
        else:
            cmodel = (
                friction_model(model, scn["plant"]) if scn["controller"].get("friction") else model
            )
            controller = build_controller(
                scn["controller"], cmodel, torque_limit=torque_limit_of(scn)
            )
        return RunObjects(
            model=cmodel,
            plant=build_plant(scn, model),
            controller=controller,
            trajectory=build_trajectory(scn["trajectory"]),
        )
    except ModelError as exc:
        raise ScenarioError(str(exc)) from None
