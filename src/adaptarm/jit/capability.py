"""Which engine can run a closed loop: one question, asked by every engine choice.

:func:`supports` is the only judge of whether the compiled loop runs a closed loop exactly;
:func:`adaptarm.simulate` (``simulation.engine``), the batch runner and
:class:`adaptarm.realtime.Controller` all ask it. It decides by what the objects declare, never
by class names or descriptions: each law, plant and sensor answers ``kernel_support()`` (None
when its kernels reproduce it exactly, otherwise the reason) and packs its own arrays, and each
model type registers its kernel set (:func:`adaptarm.models.kernels.register_kernels`). An
object that declares nothing is refused, so a new option or a subclass can never silently run
an older compiled law.
"""

from __future__ import annotations

from ..models.kernels import kernels_for


def _declared(obj, what: str) -> str | None:
    ask = getattr(obj, "kernel_support", None)
    if ask is None:
        return f"{what} {type(obj).__name__} declares no compiled kernels"
    return ask()


def plant_kernel_model(plant, controller_model):
    """The model whose kernels give the plant's D, C, G in a loop shared with the controller:
    the plant's own model where it has the controller's kernel set (friction columns
    included), otherwise its rigid ``kernel_model`` (the plant's friction then comes in its
    arrays, :meth:`adaptarm.plants.AnalyticPlant.arrays`)."""
    full = getattr(plant, "model", None)
    rigid = getattr(plant, "kernel_model", full)
    # a plant whose friction is its own (the Pinocchio plant) offers it as a model with
    # friction columns, for a controller whose model has them (a fault wrapper's inner plant)
    fm = getattr(getattr(plant, "plant", plant), "friction_model", None)
    if fm is not None:
        kf, kc = kernels_for(fm), kernels_for(controller_model)
        if kf is not None and kc is not None and kf.module == kc.module:
            return fm
    if full is None or full is rigid:
        return rigid
    kf, kc = kernels_for(full), kernels_for(controller_model)
    if kf is not None and kc is not None and kf.module == kc.module:
        return full
    return rigid


def supports(
    plant,
    controller,
    sensor=None,
    *,
    mode: str = "sampled",
    metrics_only: bool = False,
    drift_monitor: dict | None = None,
) -> str | None:
    """Why the compiled loop cannot run this closed loop, or None when it can.

    Parameters
    ----------
    plant, controller, sensor
        The built objects (``sensor`` None: exact measurements; ``plant`` None: the controller
        alone, as :class:`adaptarm.realtime.Controller` runs it).
    mode : str
        ``simulation.mode``; the compiled loop is sampled-data only.
    metrics_only : bool
        The caller keeps no time series (the batch runner), so post-processing that reads
        every sample (the drift monitor's flags, ``drift_monitor.tolerance``) cannot run.
    drift_monitor : dict, optional
        The scenario's ``[drift_monitor]`` section.
    """
    if mode != "sampled":
        return "the compiled loop is sampled-data only (simulation.mode = 'sampled')"
    for obj, what in ((plant, "plant"), (controller, "controller"), (sensor, "sensor")):
        if obj is not None:
            reason = _declared(obj, what)
            if reason:
                return reason
    if getattr(plant, "payload", None) is not None and not getattr(plant, "payload_kernels", False):
        return f"plant {type(plant).__name__} has no compiled payload change"
    cm = controller.model
    if plant is None:
        if kernels_for(cm) is None:
            return f"robot model {type(cm).__name__} has no compiled kernels"
        return None
    pm = plant_kernel_model(plant, cm)
    ks = kernels_for(pm) if pm is not None else None
    if ks is None:
        return f"robot model {type(pm).__name__} has no compiled kernels"
    kc = kernels_for(cm)
    if kc is None or kc.module != ks.module:
        return f"the controller's model {type(cm).__name__} has no kernels shared with the plant's"
    if controller.dof != plant.dof:
        return f"joint counts differ: plant {plant.dof}, controller {controller.dof}"
    if ks.geometry_key(ks.geometry(pm)) != ks.geometry_key(ks.geometry(cm)):
        return "the controller's model has another geometry than the plant's"
    if metrics_only and drift_monitor:
        if drift_monitor.get("enabled", True) and drift_monitor.get("tolerance") is not None:
            return "the drift monitor's flags (a tolerance) need every sample"
    return None


__all__ = ["supports", "plant_kernel_model"]
