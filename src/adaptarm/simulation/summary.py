"""The run metrics (metrics.json), defined once: a kernel accumulates them over the output grid,
one function turns the row into the metrics dict.

The compiled batch accumulates the row inside its loop (it stores no time series), and
:func:`result_metrics` (``Result.metrics()``) runs the same kernel over a Result's arrays,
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

from ..control.identification import EXCITATION_THRESHOLD as EXCITATION_THRESHOLD
from ..control.identification import EXCITATION_WINDOW as EXCITATION_WINDOW
from ..control.identification import NOT_EXCITED as NOT_EXCITED
from ..control.identification import excitation_settings as excitation_settings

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
    metrics_of(e, np.ascontiguousarray(tau, dtype=float), np.ascontiguousarray(V, dtype=float), row)
    return row


def clean(x):
    """JSON-safe: floats, lists; NaN and inf become None."""
    kind = type(x)  # the common types first, by identity (a run's metrics are mostly these)
    if kind is float:
        return x if math.isfinite(x) else None
    if kind is list:
        return [v if type(v) is float and math.isfinite(v) else clean(v) for v in x]
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())  # (a list, or a scalar for a 0-d array)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def metrics_dict(
    row,
    n_out: int,
    *,
    P_final,
    true_parameters,
    target_parameters,
    law: str,
    duration: float,
    drift: dict | None = None,
) -> dict[str, Any]:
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
        "rms_error": row[:n],
        "max_abs_error": row[n : 2 * n],
        "final_error": row[2 * n : 3 * n],
        "max_abs_torque": row[3 * n : 4 * n],
        "final_parameters": P_final,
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


def result_metrics(result) -> dict[str, Any]:
    """metrics.json of a :class:`~adaptarm.simulation.result.Result`: the metric row over its
    output grid (:func:`series_row`) through :func:`metrics_dict`, with the drift monitor's
    entry (:func:`drift_summary`) where the drift monitor left its series in the Result.

    After a payload change the parameter errors are to the truth and target in force at the
    end, and the step of V at the change (where the truth it measures changes) is not counted
    in ``lyapunov.max_increase``.
    """
    out = metrics_dict(
        series_row(result.e, result.tau, result.V),
        result.t.size,
        P_final=result.P_hat[-1],
        true_parameters=result.true_parameters_at(result.t[-1]),
        target_parameters=result.target_parameters_at(result.t[-1]),
        law=result.controller.get("law"),
        duration=float(result.t[-1]),
        drift=drift_summary(result),
    )
    at, lyap = result.parameter_change_at, out["lyapunov"]
    k = None if at is None else int(np.searchsorted(result.t, at))
    if lyap["max_increase"] is not None and k is not None and 0 < k < result.t.size:
        # V of the new truth (D', P') starts at the change: its step there is no rise of V
        dV = np.delete(np.diff(np.asarray(result.V, float)), k - 1)
        lyap["max_increase"] = float(max(0.0, dV.max())) if dV.size else 0.0
    return out


def drift_summary(result) -> dict[str, Any] | None:
    """The ``drift_monitor`` entry of metrics.json from the series that
    :func:`adaptarm.analysis.drift.attach_drift_monitor` put in ``result.extra``, or None when
    the result has no monitor.

    Keys: ``ratio_estimate`` (final a_i / a_1 per joint, or ``"not excited"`` where no pair of
    copies linking the joint to joint 1 has both rows excited), ``expected_ratio``,
    ``true_ratio`` (of the simulated plant at the end), ``tolerance``, ``flagged`` (per joint,
    at the end; only excited joints), ``flagged_since`` (the time from which each flagged joint
    stayed flagged), ``input_scaling_estimate`` (final a_i, with a nominal P, or
    ``"not excited"``), ``excited`` (per row: excited by the end) and the excitation measure's
    ``excitation_window`` and ``excitation_threshold`` (``[drift_monitor]`` keys, defaults
    5 s and 1e-3).
    """
    extra = result.extra
    if "drift_ratio" not in extra:
        return None
    cfg = {}
    if result.scenario and isinstance(result.scenario.get("drift_monitor"), dict):
        cfg = result.scenario["drift_monitor"]
    window, threshold = excitation_settings(cfg)
    A_hat = np.asarray(result.input_scaling_estimate, float)
    A_end = extra["input_scaling"][-1] if "input_scaling" in extra else result.input_scaling
    A_end = np.asarray(A_end, float)
    ratio = extra["drift_ratio"][-1].tolist()
    abs_est = None
    if "drift_input_scaling" in extra:
        abs_est = extra["drift_input_scaling"][-1].tolist()
    if "drift_excited" in extra:
        G = extra["drift_excited"][-1] > 0.5
        excited_rows = [bool(b) for b in G]
        if not G.all():  # an estimate missing where a row has not been excited
            ratio = [NOT_EXCITED if not math.isfinite(v) else v for v in ratio]
        if abs_est is not None:
            abs_est = [v if G[i] else NOT_EXCITED for i, v in enumerate(abs_est)]
    else:
        excited_rows = None
    out: dict[str, Any] = {
        "ratio_estimate": ratio,
        "expected_ratio": cfg.get("expected_ratio") or (A_hat / A_hat[0]),
        "true_ratio": A_end / A_end[0],
        "tolerance": cfg.get("tolerance"),
        "flagged": None,
        "flagged_since": None,
        "input_scaling_estimate": abs_est,
        "excited": excited_rows,
        "excitation_window": window,
        "excitation_threshold": threshold,
    }
    if "drift_flagged" in extra:
        F = extra["drift_flagged"] > 0.5
        out["flagged"] = [bool(b) for b in F[-1]]
        since: list[float | None] = []
        for i in range(F.shape[1]):
            if not F[-1, i]:
                since.append(None)
                continue
            clear = np.flatnonzero(~F[:, i])
            t = result.t
            since.append(float(t[clear[-1] + 1]) if clear.size else float(t[0]))
        out["flagged_since"] = since
    return out


__all__ = [
    "ROW_FIELDS",
    "ROW_SCALARS",
    "row_size",
    "metrics_add",
    "metrics_finish",
    "metrics_of",
    "series_row",
    "metrics_dict",
    "result_metrics",
    "drift_summary",
    "NOT_EXCITED",
    "excitation_settings",
    "EXCITATION_WINDOW",
    "EXCITATION_THRESHOLD",
    "clean",
]
