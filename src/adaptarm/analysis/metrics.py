"""Summary metrics of a run (the content of metrics.json), by the one definition of
:mod:`adaptarm.simulation.summary` that the compiled batch uses too."""

from __future__ import annotations

from typing import Any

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


#: units of the entries of metrics.json (``units`` beside the metrics); the parameters of P
#: carry the units of their entries (kg m^2, kg m, ...: one per row of the model's layout)
METRIC_UNITS = {
    "rms_error": "rad",
    "max_abs_error": "rad",
    "final_error": "rad",
    "max_abs_torque": "N m",
    "final_parameters": "units of the entries of P",
    "parameter_error": "units of P",
    "lyapunov": "J (V of Eq. A1)",
    "duration": "s",
    "drift_monitor": "1 (ratios and input scaling a_i), s (flagged_since, excitation_window)",
}


def annotate_metrics(metrics: dict[str, Any], result) -> dict[str, Any]:
    """metrics.json as written: ``metrics`` with the ``units`` of its entries and, in a run
    with a payload change, ``lyapunov.max_increase_excludes`` saying that the step of V at the
    change is not counted (V of the new truth from there; the step is left out by
    :func:`adaptarm.simulation.summary.result_metrics`)."""
    out = dict(metrics)
    out["units"] = {k: v for k, v in METRIC_UNITS.items() if k in metrics}
    at = getattr(result, "parameter_change_at", None)
    lyap = out.get("lyapunov")
    if at is not None and isinstance(lyap, dict) and lyap.get("max_increase") is not None:
        out["lyapunov"] = {
            **lyap,
            "max_increase_excludes": (
                f"the step of V at the payload change at t = {float(at):g} s (expected: V measures "
                "the distance to the new truth from there)"
            ),
        }
    return out


__all__ = ["compute_metrics", "annotate_metrics", "METRIC_UNITS", "_clean"]
