"""Summary metrics of a run (the content of metrics.json), by the one definition of
:mod:`adaptarm.simulation.summary` that the compiled batch uses too."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..simulation.summary import clean as _clean
from ..simulation.summary import result_metrics


def compute_metrics(result) -> dict[str, Any]:
    """Metrics over the output grid: :meth:`Result.metrics()
    <adaptarm.simulation.result.Result.metrics>`, defined once in
    :func:`adaptarm.simulation.summary.result_metrics`.

    Returns
    -------
    dict
        ``rms_error``, ``max_abs_error``, ``final_error`` (per joint, rad), ``max_abs_torque``
        (per joint, N m), ``final_parameters`` (P_hat(T)), ``parameter_error`` (distance of
        P_hat(T) to P and to M(A_hat A^-1) P at the end, Eq. 24, after a payload change
        where there is one), ``lyapunov`` with ``V0``, ``V_final`` and ``max_increase``
        (largest rise of V between consecutive samples, but for the step of V at a payload
        change) and the drift monitor's entry; see
        :func:`adaptarm.simulation.summary.result_metrics`.
    """
    return result_metrics(result)


__all__ = ["compute_metrics", "_clean"]
