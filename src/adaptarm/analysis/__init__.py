"""Analysis of runs: metrics and the Lyapunov function of Eq. (A1)."""

from .lyapunov import dissipation, lyapunov
from .metrics import compute_metrics

__all__ = ["lyapunov", "dissipation", "compute_metrics"]
