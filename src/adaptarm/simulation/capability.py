"""Which engine can run a closed loop: one question, asked by every engine choice.

:func:`supports` is the only judge of whether the compiled loop runs a closed loop exactly;
:func:`adaptarm.simulate` (``simulation.engine``), the batch runner and
:class:`adaptarm.realtime.Controller` all ask it. It decides by what the objects declare, never
by class names or descriptions: each law, plant and sensor answers ``kernel_support()`` (None
when its kernels reproduce it exactly, otherwise the reason) and packs its own arrays, and each
model type registers its kernel set (:func:`adaptarm.compiled.engine.register_kernels`). An
object that declares nothing is refused, so a new option or a subclass can never silently run
an older compiled law.
"""

from __future__ import annotations

import numpy as np


def _declared(obj, what: str) -> str | None:
    ask = getattr(obj, "kernel_support", None)
    if ask is None:
        return f"{what} {type(obj).__name__} declares no compiled kernels"
    return ask()


def supports(plant, controller, sensor=None, *, mode: str = "sampled",
             metrics_only: bool = False, drift_monitor: dict | None = None) -> str | None:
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
    from ..compiled.engine import kernels_for

    if mode != "sampled":
        return "the compiled loop is sampled-data only (simulation.mode = 'sampled')"
    for obj, what in ((plant, "plant"), (controller, "controller"), (sensor, "sensor")):
        if obj is not None:
            reason = _declared(obj, what)
            if reason:
                return reason
    cm = controller.model
    if plant is None:
        if kernels_for(cm) is None:
            return f"robot model {type(cm).__name__} has no compiled kernels"
        return None
    pm = getattr(plant, "kernel_model", None)  # the rigid model under friction and faults
    ks = kernels_for(pm) if pm is not None else None
    if ks is None:
        return f"robot model {type(pm).__name__} has no compiled kernels"
    if kernels_for(cm) is not ks:
        return f"the controller's model {type(cm).__name__} has no kernels shared with the plant's"
    if controller.dof != plant.dof:
        return f"joint counts differ: plant {plant.dof}, controller {controller.dof}"
    if not np.array_equal(ks.geometry(pm), ks.geometry(cm)):
        return "the controller's model has another geometry than the plant's"
    if metrics_only and drift_monitor:
        if drift_monitor.get("enabled", True) and drift_monitor.get("tolerance") is not None:
            return "the drift monitor's flags (a tolerance) need every sample"
    return None


__all__ = ["supports"]
