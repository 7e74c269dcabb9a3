"""Controllers: the paper's adaptive law (Eqs. 17, 18, 23), its non-adaptive variant, computed
torque (Eq. 14) and the laws compared with it (PD plus gravity, Slotine-Li, composite
adaptation, concurrent learning: :mod:`adaptarm.control.laws`), with the error filter H(s) of
Eq. (2)."""

from .adaptive import AdaptiveController, non_adaptive
from .base import Controller, Reference, Signals
from .computed_torque import ComputedTorqueController
from .filters import ErrorFilter
from .law import Key, Law, LawError, load_law
from .laws import (
    CompositeController,
    ConcurrentLearningController,
    PDGravityController,
    SlotineLiController,
)

__all__ = [
    "Law",
    "Key",
    "LawError",
    "load_law",
    "Controller",
    "Reference",
    "Signals",
    "AdaptiveController",
    "non_adaptive",
    "ComputedTorqueController",
    "ErrorFilter",
    "PDGravityController",
    "SlotineLiController",
    "CompositeController",
    "ConcurrentLearningController",
]
