"""Plants: the true physics that a controller drives (Eq. 4)."""

from .analytic import AnalyticPlant
from .base import Plant

__all__ = ["Plant", "AnalyticPlant"]
