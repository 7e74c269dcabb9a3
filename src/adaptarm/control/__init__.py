"""Controllers: the paper's adaptive law (Eqs. 17, 18, 23), its non-adaptive variant and
computed torque (Eq. 14), with the error filter H(s) of Eq. (2)."""

from .adaptive import AdaptiveController, non_adaptive
from .base import Controller, Reference, Signals
from .computed_torque import ComputedTorqueController
from .filters import ErrorFilter

__all__ = [
    "Controller",
    "Reference",
    "Signals",
    "AdaptiveController",
    "non_adaptive",
    "ComputedTorqueController",
    "ErrorFilter",
]
