"""Closed-loop simulation engines and their result object."""

from .continuous import assemble_result, closed_loop_rhs, output_grid, segments, simulate_continuous
from .result import Result

__all__ = [
    "Result",
    "simulate_continuous",
    "closed_loop_rhs",
    "assemble_result",
    "output_grid",
    "segments",
]
