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
    """Run a scenario (path, dict or :class:`Scenario`) and return its :class:`Result`
    (:func:`adaptarm.runner.simulate`)."""
    from .runner import simulate as run

    return run(scenario)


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
