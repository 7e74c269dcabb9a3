"""adaptarm: adaptive control of robot manipulators with unknown actuator gains.

The small public surface::

    scn = adaptarm.load_scenario("paper.toml")   # validate (one-line ScenarioError if bad)
    res = adaptarm.simulate(scn)                  # -> adaptarm.Result
    res.metrics()
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import AdaptarmError, ModelError, ScenarioError, SimulationError

if TYPE_CHECKING:  # imported on first use (PEP 562 __getattr__ below): `import adaptarm` is fast
    from . import realtime as realtime  # a module, not in __all__ (a star import stays lazy)
    from .control.law import Key, Law
    from .scenario import Scenario, load_scenario
    from .simulation.result import Result

#: public name -> (module, attribute or None for the module itself), imported on first access
_LAZY = {
    "Scenario": (".scenario", "Scenario"),
    "load_scenario": (".scenario", "load_scenario"),
    "Result": (".simulation.result", "Result"),
    "realtime": (".realtime", None),  # adaptarm.realtime.Controller: the controller for your loop
    "Law": (".control.law", "Law"),  # write your own law: adaptarm.control.law
    "Key": (".control.law", "Key"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        mod = importlib.import_module(module, __name__)
        value = mod if attr is None else getattr(mod, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def simulate(scenario: Any) -> Result:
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
    "Law",
    "Key",
    "AdaptarmError",
    "ScenarioError",
    "ModelError",
    "SimulationError",
]
