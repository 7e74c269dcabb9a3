"""Summary metrics of a run (the content of metrics.json), by the one definition of
:mod:`adaptarm.simulation.summary` that the compiled batch uses too."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..simulation.summary import clean as _clean
from ..simulation.summary import metrics_dict, series_row


def compute_metrics(result) -> dict[str, Any]:
    """Metrics over the output grid.

    Returns
    -------
    dict
        ``rms_error``, ``max_abs_error``, ``final_error`` (per joint, rad), ``max_abs_torque``
        (per joint, N m), ``final_parameters`` (P_hat(T)), ``parameter_error`` (distance of
        P_hat(T) to P and to M(A_hat A^-1) P at the end, Eq. 24, after a payload change
        where there is one) and ``lyapunov`` with ``V0``,
        ``V_final`` and ``max_increase`` (largest rise of V between consecutive samples, but for
        the step of V at a payload change, where the truth it measures changes); see
        :func:`adaptarm.simulation.summary.metrics_dict`.
    """
    from .drift import drift_summary

    out = metrics_dict(
        series_row(result.e, result.tau, result.V), result.t.size,
        P_final=result.P_hat[-1], true_parameters=result.true_parameters_at(result.t[-1]),
        target_parameters=result.target_parameters_at(result.t[-1]),
        law=result.controller.get("law"),
        duration=float(result.t[-1]), drift=drift_summary(result),
    )
    at, lyap = result.parameter_change_at, out["lyapunov"]
    k = None if at is None else int(np.searchsorted(result.t, at))
    if lyap["max_increase"] is not None and k is not None and 0 < k < result.t.size:
        # V of the new truth (D', P') starts at the change: its step there is no rise of V
        dV = np.delete(np.diff(np.asarray(result.V, float)), k - 1)
        lyap["max_increase"] = float(max(0.0, dV.max())) if dV.size else 0.0
    return out


__all__ = ["compute_metrics", "_clean"]
