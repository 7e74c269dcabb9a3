"""adaptarm: adaptive control of robot manipulators with unknown actuator gains.

The small public surface::

    scn = adaptarm.load_scenario("paper.toml")   # validate (one-line ScenarioError if bad)
    res = adaptarm.simulate(scn)                  # -> adaptarm.Result
    res.metrics()
"""

from __future__ import annotations

__version__ = "0.1.0"

from typing import TYPE_CHECKING

from .errors import AdaptarmError, ModelError, ScenarioError, SimulationError

if TYPE_CHECKING:  # imported on first use (PEP 562 __getattr__ below): `import adaptarm` is fast
    from . import realtime
    from .scenario import Scenario, load_scenario
    from .simulation.result import Result

#: public name -> (module, attribute or None for the module itself), imported on first access
_LAZY = {
    "Scenario": (".scenario", "Scenario"),
    "load_scenario": (".scenario", "load_scenario"),
    "Result": (".simulation.result", "Result"),
    "realtime": (".realtime", None),  # adaptarm.realtime.Controller: the controller for your loop
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        mod = importlib.import_module(module, __name__)
        value = mod if attr is None else getattr(mod, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def simulate(scenario) -> Result:
    """Run a scenario (path, dict or :class:`Scenario`) and return its :class:`Result`."""
    from .scenario import build, build_sensor, load_scenario
    from .simulation.continuous import simulate_continuous
    from .simulation.sampled import simulate_sampled

    scn = load_scenario(scenario)
    objs = build(scn)
    sim = scn["simulation"]
    plant = scn["plant"]
    engine = simulate_continuous
    if sim["mode"] == "continuous":
        extra = {"method": sim["method"], "rtol": sim["rtol"], "atol": sim["atol"],
                 "max_evaluations": sim["max_evaluations"], "max_wall_s": sim["max_wall_s"]}
    else:
        from .compiled.engine import choose_engine

        engine = choose_engine(scn, objs, simulate_sampled)
        extra = {}
        extra.update(rate_hz=sim["rate_hz"], substeps=sim["substeps"], sensor=build_sensor(scn))
        if engine is simulate_sampled:  # the compiled loop is one call: no budget to check
            extra["max_wall_s"] = sim["max_wall_s"]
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
