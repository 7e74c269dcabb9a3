"""Summary metrics of a run (the content of metrics.json)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _clean(x):
    """JSON-safe: floats, lists; NaN and inf become None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def compute_metrics(result) -> dict[str, Any]:
    """Metrics over the output grid.

    Returns
    -------
    dict
        ``rms_error``, ``max_abs_error``, ``final_error`` (per joint, rad), ``max_abs_torque``
        (per joint, N m), ``final_parameters`` (P_hat(T)), ``parameter_error`` (distance of
        P_hat(T) to P and to M(A_hat A^-1) P, Eq. 24) and ``lyapunov`` with ``V0``,
        ``V_final`` and ``max_increase`` (largest rise of V between consecutive samples).
    """
    e = result.e
    V = result.V
    if np.all(np.isfinite(V)) and V.size > 1:
        lyap = {"V0": V[0], "V_final": V[-1], "max_increase": float(max(0.0, np.diff(V).max()))}
    else:
        lyap = {"V0": None, "V_final": None, "max_increase": None}
    P_final = result.P_hat[-1]
    out = {
        "rms_error": np.sqrt(np.mean(e**2, axis=0)),
        "max_abs_error": np.abs(e).max(axis=0),
        "final_error": np.abs(e[-1]),
        "max_abs_torque": np.abs(result.tau).max(axis=0),
        "final_parameters": P_final,
        "parameter_error": {
            "to_true": float(np.linalg.norm(P_final - result.true_parameters)),
            "to_scaled_true": float(np.linalg.norm(P_final - result.target_parameters)),
        },
        "lyapunov": lyap,
        "controller": result.controller.get("law"),
        "duration": float(result.t[-1]),
    }
    from .drift import drift_summary

    drift = drift_summary(result)
    if drift is not None:
        out["drift_monitor"] = drift
    return _clean(out)
