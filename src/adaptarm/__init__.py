"""adaptarm: adaptive control of robot manipulators with unknown actuator gains.

The small public surface::

    scn = adaptarm.load_scenario("paper.toml")   # validate (one-line ScenarioError if bad)
    res = adaptarm.simulate(scn)                  # -> adaptarm.Result
    res.metrics()
"""

from __future__ import annotations

from ._version import __version__

from .errors import AdaptarmError, ModelError, ScenarioError, SimulationError
from .scenario import Scenario, load_scenario
from .simulation.result import Result
from . import realtime  # noqa: E402  (adaptarm.realtime.Controller: the controller for your loop)


def simulate(scenario) -> Result:
    """Run a scenario (path, dict or :class:`Scenario`) and return its :class:`Result`."""
    from .scenario import build, build_sensor
    from .simulation.continuous import simulate_continuous
    from .simulation.sampled import simulate_sampled

    scn = load_scenario(scenario)
    objs = build(scn)
    sim = scn["simulation"]
    plant = scn["plant"]
    extra = {"method": sim["method"], "rtol": sim["rtol"], "atol": sim["atol"],
             "max_evaluations": sim["max_evaluations"]}
    engine = simulate_continuous
    if sim["mode"] == "sampled":
        from .compiled.engine import choose_engine

        engine = choose_engine(scn, objs, simulate_sampled)
        extra = {}
        extra.update(rate_hz=sim["rate_hz"], substeps=sim["substeps"], sensor=build_sensor(scn))
    result = engine(
        objs.plant,
        objs.controller,
        objs.trajectory,
        **extra,
        duration=sim["duration"],
        output_dt=sim["output_dt"],
        initial_q=plant["initial_q"],
        initial_qd=plant["initial_qd"],
        true_model=objs.model,
        scenario=scn.to_dict(),
    )
    from .analysis.drift import attach_drift_monitor

    return attach_drift_monitor(result, objs.model, scn["drift_monitor"])


__all__ = [
    "__version__",
    "load_scenario",
    "simulate",
    "Scenario",
    "Result",
    "AdaptarmError",
    "ScenarioError",
    "ModelError",
    "SimulationError",
]
