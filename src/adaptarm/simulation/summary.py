"""The run metrics (metrics.json), defined once: a kernel accumulates them over the output grid,
one function turns the row into the metrics dict.

The compiled batch accumulates the row inside its loop (it stores no time series), and
:func:`adaptarm.analysis.metrics.compute_metrics` runs the same kernel over a Result's arrays,
so the two cannot differ.

Row layout, n joints (:data:`ROW_FIELDS`): sum of e_i^2 (n; after :func:`metrics_finish` the
RMS), max |e_i| (n), |e_i(T)| (n), max |tau_i| (n), then V(0), V(T), the largest rise of V
between consecutive output points, and the number of output points where V is not finite.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

#: per-joint blocks of the row, in order, then the scalar entries
ROW_FIELDS = ("rms_error", "max_abs_error", "final_error", "max_abs_torque")
ROW_SCALARS = ("V0", "V_final", "max_increase", "V_nonfinite")


def row_size(n: int) -> int:
    """Length of a metric row for n joints."""
    return len(ROW_FIELDS) * n + len(ROW_SCALARS)


def metrics_add(row, k, e, tau, v):
    """Add output point ``k`` (0, 1, ...) with error e, torque tau and V = v to ``row``."""
    n = e.shape[0]
    if k == 0:
        for i in range(row.shape[0]):
            row[i] = 0.0
    for i in range(n):
        row[i] += e[i] * e[i]
        row[n + i] = max(row[n + i], abs(e[i]))
        row[2 * n + i] = abs(e[i])
        row[3 * n + i] = max(row[3 * n + i], abs(tau[i]))
    o = 4 * n
    if not math.isfinite(v):
        row[o + 3] += 1.0
    if k == 0:
        row[o] = v
    else:
        row[o + 2] = max(row[o + 2], v - row[o + 1])
    row[o + 1] = v


def metrics_finish(row, n, n_out):
    """Sums of squares to RMS over ``n_out`` output points."""
    for i in range(n):
        row[i] = math.sqrt(row[i] / n_out)


metrics_add_jit = numba.njit(cache=True, inline="always")(metrics_add)
metrics_finish_jit = numba.njit(cache=True, inline="always")(metrics_finish)


@numba.njit(cache=True)
def metrics_of(E, TAU, V, row):  # pragma: no cover - compiled
    """The metric row of whole time series E, TAU (N, n) and V (N,)."""
    N = E.shape[0]
    for k in range(N):
        metrics_add_jit(row, k, E[k], TAU[k], V[k])
    metrics_finish_jit(row, E.shape[1], N)


def series_row(e, tau, V) -> np.ndarray:
    """The metric row of a run's output-grid series."""
    e = np.ascontiguousarray(e, dtype=float)
    row = np.empty(row_size(e.shape[1]))
    metrics_of(e, np.ascontiguousarray(tau, dtype=float), np.ascontiguousarray(V, dtype=float),
               row)
    return row


def clean(x):
    """JSON-safe: floats, lists; NaN and inf become None."""
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def metrics_dict(row, n_out: int, *, P_final, true_parameters, target_parameters, law: str,
                 duration: float, drift: dict | None = None) -> dict[str, Any]:
    """metrics.json of one run from its metric row (see the module notes).

    Keys: ``rms_error``, ``max_abs_error``, ``final_error`` (per joint, rad), ``max_abs_torque``
    (per joint, N m), ``final_parameters`` (P_hat(T)), ``parameter_error`` (distance of P_hat(T)
    to P and to M(A_hat A^-1) P, Eq. 24), ``lyapunov`` (``V0``, ``V_final``, ``max_increase``:
    the largest rise of V between consecutive output points; None unless V is finite at every
    output point of a run with more than one), ``controller`` (the law), ``duration``, and
    ``drift_monitor`` where given.
    """
    row = np.asarray(row, float)
    n = (row.size - len(ROW_SCALARS)) // len(ROW_FIELDS)
    o = 4 * n
    if row[o + 3] == 0 and n_out > 1:
        lyap = {"V0": row[o], "V_final": row[o + 1], "max_increase": float(max(0.0, row[o + 2]))}
    else:
        lyap = {"V0": None, "V_final": None, "max_increase": None}
    P_final = np.asarray(P_final, float)
    out = {
        "rms_error": row[:n], "max_abs_error": row[n:2 * n], "final_error": row[2 * n:3 * n],
        "max_abs_torque": row[3 * n:4 * n], "final_parameters": P_final,
        "parameter_error": {
            "to_true": float(np.linalg.norm(P_final - true_parameters)),
            "to_scaled_true": float(np.linalg.norm(P_final - target_parameters)),
        },
        "lyapunov": lyap,
        "controller": law,
        "duration": float(duration),
    }
    if drift is not None:
        out["drift_monitor"] = drift
    return clean(out)


__all__ = ["ROW_FIELDS", "ROW_SCALARS", "row_size", "metrics_add", "metrics_finish",
           "metrics_of", "series_row", "metrics_dict", "clean"]
