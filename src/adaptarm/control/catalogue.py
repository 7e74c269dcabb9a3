"""The built-in controller laws a scenario names (``[controller] law = ...``), one declarative
entry each: the law's name, the ``[controller]`` keys it takes beside the common ones (``law``,
``friction``, ``filter``), and the function that builds its controller from a validated
``[controller]`` table and a model.

The scenario schema (:mod:`adaptarm.scenario.schema`) reads which keys belong to which law from
here, and :func:`adaptarm.scenario.build_controller` builds through the entry of the law named.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .adaptive import AdaptiveController
from .base import Controller
from .computed_torque import ComputedTorqueController
from .filters import ErrorFilter
from .law import BuiltinLaw
from .laws import (
    CompositeController,
    ConcurrentLearningController,
    PDGravityController,
    SlotineLiController,
)
from .robust import make_robust


@dataclass(frozen=True)
class Entry:
    """One built-in law of the ``[controller]`` section.

    Attributes
    ----------
    name : str
        The scenario's ``law`` value.
    cls : type
        Its class, a :class:`~adaptarm.control.law.BuiltinLaw` (declared through the Law
        interface; several names may share one, as ``adaptive`` and ``non-adaptive`` do).
    keys : tuple of str
        The keys of :data:`LAW_KEYS` the law takes (``initial_parameter_scale`` goes with
        ``initial_parameters``).
    build : callable
        ``build(ctrl, model, *, filter, torque_limit)``: the controller of the validated
        ``[controller]`` table ``ctrl`` on ``model``, with the ErrorFilter ``filter`` and the
        plant's torque limit (for anti-windup, or None).
    ordinary : bool
        Whether the law adapts the ordinary parameters theta (A = I assumed): ``gamma`` is
        sized by them, and ``initial_parameters`` may be theta_hat(0) or a row-decoupled
        P_hat(0).
    """

    name: str
    cls: type[BuiltinLaw]
    keys: tuple[str, ...]
    build: Callable[..., Controller]
    ordinary: bool = False


def initial_estimates(ctrl: Mapping[str, Any], model) -> tuple[Any, Any]:
    """A_hat and P_hat(0) of a validated ``[controller]`` table (``initial_parameter_scale``:
    P_hat(0) = scale * P, the true row-decoupled P; ``"zeros"``: the controller's zeros)."""
    A_hat = ctrl.get("input_scaling_estimate", 1.0)
    P_hat0 = ctrl.get("initial_parameters")
    if ctrl.get("initial_parameter_scale") is not None:
        P_hat0 = ctrl["initial_parameter_scale"] * np.asarray(model.parameters, float)
    elif isinstance(P_hat0, str):  # "zeros"
        P_hat0 = None
    return A_hat, P_hat0


def _computed_torque(cls, ctrl, model, *, filter: ErrorFilter, torque_limit=None) -> Controller:
    A_hat, _ = initial_estimates(ctrl, model)
    return cls(
        model,
        A_hat=A_hat,
        Kp=ctrl["Kp"],
        Kv=ctrl["Kv"],
        model_parameters=ctrl["model_parameters"],
        filter=filter,
    )


def _adaptive(
    ctrl, model, *, filter: ErrorFilter, torque_limit=None, adapt: bool = True
) -> Controller:
    A_hat, P_hat0 = initial_estimates(ctrl, model)
    robust = make_robust(ctrl.get("robust"), model.dof)
    anti_windup = ctrl.get("anti_windup", "none")
    return AdaptiveController(
        model,
        Gamma=ctrl["gamma"] if adapt else 1.0,
        adapt=adapt,
        robust=robust,
        torque_limit=torque_limit if anti_windup != "none" else None,
        anti_windup=anti_windup,
        A_hat=A_hat,
        K=ctrl["K"],
        Ki=ctrl["Ki"],
        P_hat0=P_hat0,
        filter=filter,
    )


def _slotine_li(ctrl, model, *, filter: ErrorFilter, torque_limit=None) -> Controller:
    _, P_hat0 = initial_estimates(ctrl, model)
    robust = make_robust(ctrl.get("robust"), model.dof)
    return SlotineLiController(
        model, K=ctrl["K"], Gamma=ctrl["gamma"], P_hat0=P_hat0, filter=filter, robust=robust
    )


def _prediction_error(ctrl, model, *, filter: ErrorFilter, torque_limit=None) -> Controller:
    """Composite adaptation or concurrent learning (the laws with a prediction error)."""
    A_hat, P_hat0 = initial_estimates(ctrl, model)
    robust = make_robust(ctrl.get("robust"), model.dof)
    common = dict(
        A_hat=A_hat,
        K=ctrl["K"],
        Ki=ctrl["Ki"],
        P_hat0=P_hat0,
        filter=filter,
        Gamma=ctrl["gamma"],
        robust=robust,
        lam_f=ctrl["prediction_filter"],
        kappa=ctrl["prediction_gain"],
    )
    if ctrl["law"] == "composite":
        return CompositeController(model, least_squares=ctrl["least_squares"], **common)
    return ConcurrentLearningController(
        model, stack_size=ctrl["stack_size"], record_tol=ctrl["record_tol"], **common
    )


_ADAPTIVE = ("K", "Ki", "initial_parameters", "input_scaling_estimate")
_MODEL_BASED = ("Kp", "Kv", "model_parameters", "input_scaling_estimate")
_PREDICTION = _ADAPTIVE + ("gamma", "robust", "prediction_filter", "prediction_gain")

#: the built-in laws by name, in the order the messages list them
CATALOGUE: dict[str, Entry] = {
    law.name: law
    for law in (
        Entry(
            "adaptive",
            AdaptiveController,
            _ADAPTIVE + ("anti_windup", "gamma", "robust"),
            _adaptive,
        ),
        Entry(
            "non-adaptive",
            AdaptiveController,
            _ADAPTIVE + ("anti_windup",),
            functools.partial(_adaptive, adapt=False),
        ),
        Entry(
            "computed-torque",
            ComputedTorqueController,
            _MODEL_BASED,
            functools.partial(_computed_torque, ComputedTorqueController),
        ),
        Entry(
            "pd-gravity",
            PDGravityController,
            _MODEL_BASED,
            functools.partial(_computed_torque, PDGravityController),
        ),
        Entry(
            "slotine-li",
            SlotineLiController,
            ("K", "initial_parameters", "gamma", "robust"),
            _slotine_li,
            ordinary=True,
        ),
        Entry(
            "composite", CompositeController, _PREDICTION + ("least_squares",), _prediction_error
        ),
        Entry(
            "concurrent-learning",
            ConcurrentLearningController,
            _PREDICTION + ("stack_size", "record_tol"),
            _prediction_error,
        ),
    )
}

LAWS = tuple(CATALOGUE)

#: the built-in laws' classes, compiled together in one law slot (chosen by ``LawArrays.law``;
#: :func:`adaptarm.control.law.slot_source`), in the catalogue's order: the first (the paper's
#: law) is the default branch
BUILTIN_LAWS: tuple[type[BuiltinLaw], ...] = tuple(
    dict.fromkeys(law.cls for law in CATALOGUE.values())
)


#: the built-in laws as their law sets, each compiled in a slot (and so a loop) of its own, so
#: that a run compiles the branches of its own set only: the laws that evaluate the regressor
#: at probes (composite adaptation, concurrent learning; their branch is half the compile
#: time of a loop that carries every built-in law) apart from the others (the paper's law, the
#: first of the first set, is that set's default branch)
def law_set_index(cls: type[BuiltinLaw]) -> int:
    """The index in :data:`BUILTIN_LAW_SETS` of a built-in law's set: 1 for a law that
    probes, else 0."""
    return 1 if cls.probes else 0


BUILTIN_LAW_SETS: tuple[tuple[type[BuiltinLaw], ...], ...] = tuple(
    tuple(cls for cls in BUILTIN_LAWS if law_set_index(cls) == k) for k in (0, 1)
)
#: the laws with gradient adaptation of P_hat: they take gamma and the robust options
GRADIENT_LAWS = tuple(name for name, law in CATALOGUE.items() if "gamma" in law.keys)

#: keys of some laws only -> the laws that take them (in the order the schema reads them)
LAW_KEYS: dict[str, tuple[str, ...]] = {
    key: tuple(name for name, law in CATALOGUE.items() if key in law.keys)
    for key in (
        "K",
        "Ki",
        "initial_parameters",
        "anti_windup",
        "gamma",
        "robust",
        "Kp",
        "Kv",
        "model_parameters",
        "input_scaling_estimate",
        "least_squares",
        "prediction_filter",
        "prediction_gain",
        "stack_size",
        "record_tol",
    )
}


def _law_list(laws) -> str:
    return "with law = " + " or ".join(repr(x) for x in laws)


#: where each key of LAW_KEYS applies, as :meth:`adaptarm.fields.Section.only` says it
LAW_WHERE = {key: _law_list(owners) for key, owners in LAW_KEYS.items()}

#: how the controller classes name a gain -> the scenario key it comes from
GAIN_KEYS = {
    "Gamma (gamma)": "controller.gamma",
    "A_hat (input_scaling_estimate)": "controller.input_scaling_estimate",
    "P_hat0 (initial_parameters)": "controller.initial_parameters",
    "model_parameters": "controller.model_parameters",
    "Ki": "controller.Ki",
    "Kp": "controller.Kp",
    "Kv": "controller.Kv",
    "K": "controller.K",
    "prediction_filter": "controller.prediction_filter",
    "prediction_gain": "controller.prediction_gain",
    "stack_size": "controller.stack_size",
    "record_tol": "controller.record_tol",
}

#: robust modifications (control/robust.py) -> the key of their one parameter
ROBUST_KINDS = {"sigma": "sigma", "e-mod": "nu", "projection": None, "deadzone": "width"}
