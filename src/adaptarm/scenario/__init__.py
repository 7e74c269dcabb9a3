"""Scenario files (TOML) and dicts: schema, validation with one-line errors, and building the
objects of a run (model, plant, controller, trajectory).

A scenario has the sections ``[robot]``, ``[plant]``, ``[controller]``, ``[trajectory]``,
``[simulation]`` and ``[drift_monitor]``. :func:`load_scenario` validates it and fills every
default, so that the :class:`Scenario` it returns says exactly what will run.

The package holds :mod:`~adaptarm.scenario.core` (the :class:`Scenario`, loading and
validation), :mod:`~adaptarm.scenario.schema` (one validator per section) and
:mod:`~adaptarm.scenario.build` (the objects of a run); the value checks are
:mod:`adaptarm.fields` and the controller laws :mod:`adaptarm.control.catalogue`.
"""

import inspect

from ..errors import AdaptarmError as AdaptarmError
from ..fields import MAX_DEPTH as MAX_DEPTH
from ..fields import REQUIRED as REQUIRED
from ..fields import TOML_LIMIT as TOML_LIMIT
from ..fields import Section as Section
from ..fields import boolean as boolean
from ..fields import choice as choice
from ..fields import keyname as keyname
from ..fields import matrix_or_vector as matrix_or_vector
from ..fields import nested_lists as nested_lists
from ..fields import number as number
from ..fields import plain as plain
from ..fields import read_toml as read_toml
from ..fields import string as string
from ..fields import string_list as string_list
from ..fields import table as table
from ..fields import vector as vector
from .build import RunObjects as RunObjects
from .build import build as build
from .build import build_controller as build_controller
from .build import build_filter as build_filter
from .build import build_model as build_model
from .build import build_payload as build_payload
from .build import build_plant as build_plant
from .build import build_sensor as build_sensor
from .build import build_trajectory as build_trajectory
from .build import friction_model as friction_model
from .build import torque_limit_of as torque_limit_of
from .core import SECTIONS as SECTIONS
from .core import Scenario as Scenario
from .core import load_scenario as load_scenario
from .core import validate as validate
from .schema import CONTINUOUS_KEYS as CONTINUOUS_KEYS
from .schema import DEFAULT_MAX_EVALUATIONS as DEFAULT_MAX_EVALUATIONS
from .schema import DEFAULT_MAX_WALL_S as DEFAULT_MAX_WALL_S
from .schema import ENGINES as ENGINES
from .schema import MAX_DURATION as MAX_DURATION
from .schema import MAX_OUTPUT_SAMPLES as MAX_OUTPUT_SAMPLES
from .schema import MAX_PLANT_STEPS as MAX_PLANT_STEPS
from .schema import MAX_SAMPLES as MAX_SAMPLES
from .schema import MAX_SUBSTEPS as MAX_SUBSTEPS
from .schema import MEMORY_FRACTION as MEMORY_FRACTION
from .schema import METHODS as METHODS
from .schema import MIN_RTOL as MIN_RTOL
from .schema import SAMPLED_KEYS as SAMPLED_KEYS
from .schema import SENSOR_KEYS as SENSOR_KEYS
from .schema import _validate_robot as _validate_robot
from .schema import available_memory as available_memory
from .schema import output_bytes as output_bytes

__all__ = [
    "AdaptarmError",
    "MAX_DEPTH",
    "REQUIRED",
    "TOML_LIMIT",
    "Section",
    "boolean",
    "choice",
    "keyname",
    "matrix_or_vector",
    "nested_lists",
    "number",
    "plain",
    "read_toml",
    "string",
    "string_list",
    "table",
    "vector",
    "RunObjects",
    "build",
    "build_controller",
    "build_filter",
    "build_model",
    "build_payload",
    "build_plant",
    "build_sensor",
    "build_trajectory",
    "friction_model",
    "torque_limit_of",
    "SECTIONS",
    "Scenario",
    "load_scenario",
    "validate",
    "CONTINUOUS_KEYS",
    "DEFAULT_MAX_EVALUATIONS",
    "DEFAULT_MAX_WALL_S",
    "ENGINES",
    "MAX_DURATION",
    "MAX_OUTPUT_SAMPLES",
    "MAX_PLANT_STEPS",
    "MAX_SAMPLES",
    "MAX_SUBSTEPS",
    "MEMORY_FRACTION",
    "METHODS",
    "MIN_RTOL",
    "SAMPLED_KEYS",
    "SENSOR_KEYS",
    "_validate_robot",
    "available_memory",
    "output_bytes",
]

#: names of the law catalogue (adaptarm.control.catalogue), imported on first use (PEP 562
#: __getattr__ below): importing the scenario package does not load the controllers
_CATALOGUE_NAMES = ("LAWS", "GRADIENT_LAWS", "ROBUST_KINDS")
__all__ += list(_CATALOGUE_NAMES)


def __getattr__(name):
    if name in _CATALOGUE_NAMES:
        from ..control import catalogue

        return getattr(catalogue, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_CATALOGUE_NAMES))


# the public functions are adaptarm.scenario's wherever they are defined: their documentation
# names them by the path users import them from (classes keep theirs: inspect finds a class's
# source through its module)
for _name in __all__:
    _obj = globals().get(_name)
    if (
        not _name.startswith("_")
        and inspect.isfunction(_obj)
        and _obj.__module__.startswith(__name__ + ".")
    ):
        _obj.__module__ = __name__
del _name, _obj
