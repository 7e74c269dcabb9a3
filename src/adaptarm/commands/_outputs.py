"""Writers shared by the subcommands: metrics.json, timeseries.csv and figures of one run."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.io import write_csv, write_json

from ._study import RECOVERY_THRESHOLD

#: time (s) within which two changes are one (and a sample is on a change's side), as
#: :func:`adaptarm.compare.recovery_time` takes the samples from a change on
_AT_TOL = 1e-9
#: the Result's time series, cut to a window by :func:`_window`
_SERIES = ("t", "q", "qd", "q_d", "qd_d", "qdd_d", "e", "r", "tau", "P_hat", "z", "V")


def changes_of(scenario) -> list[tuple[str, float]]:
    """The changes of a scenario's plant, ``(what, at)`` in time order: the payload
    (``plant.payload.at``) and the step or ramp of the input scaling
    (``plant.input_scaling_change``: ``"input scaling step"``, ``"input scaling ramp"``, from
    the start of the ramp); two at the same time are one (``"payload, input scaling step"``)."""
    plant = (scenario or {}).get("plant") or {}
    found = []
    payload = plant.get("payload")
    if isinstance(payload, dict) and payload.get("at") is not None:
        found.append(("payload", float(payload["at"])))
    change = plant.get("input_scaling_change")
    if isinstance(change, dict) and change.get("at") is not None:
        found.append((f"input scaling {change.get('kind', 'step')}", float(change["at"])))
    found.sort(key=lambda c: c[1])
    out: list[tuple[str, float]] = []
    for what, at in found:
        if out and abs(at - out[-1][1]) <= _AT_TOL:
            out[-1] = (f"{out[-1][0]}, {what}", out[-1][1])
        else:
            out.append((what, at))
    return out


def _window(result, a: int, b: int):
    """``result`` cut to its output samples ``a:b`` (every time series, ``extra``'s too)."""
    N = result.t.size
    cut = {k: getattr(result, k)[a:b] for k in _SERIES}
    extra = {
        k: (v[a:b] if np.ndim(v) and np.shape(v)[0] == N else v) for k, v in result.extra.items()
    }
    return dataclasses.replace(result, **cut, extra=extra)


def change_metrics(result, threshold: float = RECOVERY_THRESHOLD) -> list[dict[str, Any]]:
    """Metrics before and after each change of the run, and the recovery time.

    Each window is the stretch of the run between two changes (or the run's start or end);
    its metrics are :func:`adaptarm.compare.run_metrics`'s (``rms_error``, ``final_error``,
    ``max_error``, ``peak_torque``, ``rms_torque``, ``parameter_error``: |P_hat - M(A_hat
    A^-1) P| at the window's end, to the truth and A in force then) over the window's output
    samples, and the recovery time is :func:`adaptarm.compare.recovery_time` from the change
    to the end of the run.

    Parameters
    ----------
    result : Result
        A finished run (with its scenario).
    threshold : float, default :data:`RECOVERY_THRESHOLD`
        Bound on |e| (rad) of the recovery time.

    Returns
    -------
    list of dict
        One per change of :func:`changes_of`: ``change`` (what), ``at`` (s), ``before`` and
        ``after`` (``from``, ``to`` in s and the metrics; ``before`` is None for a change at
        the first sample), ``recovery_time`` (s; None where |e| is still above the bound at
        the end) and ``recovery`` (``"recovered"`` or ``"never"``).
    """
    from adaptarm.compare import RANK_METRICS, recovery_time, run_metrics
    from adaptarm.simulation.summary import clean

    changes = changes_of(result.scenario)
    t = np.asarray(result.t, float)
    keys = [k for k in RANK_METRICS if k != "recovery_time"]
    edges = [0.0] + [at for _, at in changes] + [float(t[-1])]
    cuts = [0] + [int(np.searchsorted(t, at - _AT_TOL)) for _, at in changes] + [t.size]

    def window(k: int):
        a, b = cuts[k], cuts[k + 1]
        if b <= a:
            return None
        row = run_metrics(_window(result, a, b), None, threshold, math.inf)
        return {"from": edges[k], "to": edges[k + 1], **{m: row[m] for m in keys}}

    wins = [window(k) for k in range(len(changes) + 1)]
    out = []
    for k, (what, at) in enumerate(changes):
        rt = recovery_time(t, result.e, at, threshold)
        out.append(
            {
                "change": what,
                "at": at,
                "before": wins[k],
                "after": wins[k + 1],
                "recovery_time": rt,
                "recovery": "never" if math.isnan(rt) else "recovered",
            }
        )
    return clean(out)


def write_run(
    folder: Path,
    result,
    *,
    plots: bool = True,
    prefix: str = "",
    torque_limit=None,
    settings=(),
    recovery_threshold: float = RECOVERY_THRESHOLD,
    fmt: str = "png",
    pool=None,
) -> dict:
    """Write ``metrics.json`` (with the ``units`` of its entries, and ``changes``: the metrics
    before and after each change of the plant and the recovery time, :func:`change_metrics`
    with ``recovery_threshold`` in rad), ``timeseries.csv`` (the columns of
    :meth:`~adaptarm.simulation.result.Result.columns`: signals, z, P_hat, the true parameters
    and the target over time),
    ``scenario.json`` (the validated scenario),
    ``run.json`` (version, controller gains, the plant's ``torque_limit``, solver statistics)
    and the figures of ``result``. ``torque_limit``: the limit the plant saturated tau to
    (:func:`adaptarm.scenario.torque_limit_of`), written per joint (null: that joint had none),
    or null for none. ``settings``: the ``--set`` changes the scenario was read with
    (:class:`~adaptarm.commands._overrides.Setting`), recorded in run.json's ``set`` in the
    order given (empty: the file as it is). ``fmt``: the figures' format (png, svg or pdf);
    ``pool``: a :class:`~adaptarm.figure_pool.FigurePool` that draws them side by side."""
    from adaptarm.analysis.metrics import annotate_metrics
    from adaptarm.compare import UNITS

    metrics = annotate_metrics(result.metrics(), result)
    metrics["changes"] = change_metrics(result, recovery_threshold)
    metrics["recovery_threshold"] = float(recovery_threshold)
    metrics["units"] = {
        **metrics["units"],
        "recovery_threshold": "rad",
        "changes": (
            "s (at, from, to, recovery_time); "
            + ", ".join(f"{k}: {UNITS[k]}" for k in UNITS if k != "recovery_time")
        ),
    }
    write_json(folder / f"{prefix}metrics.json", metrics)
    if result.scenario is not None:  # what made the run: it reruns unchanged
        write_json(folder / f"{prefix}scenario.json", result.scenario)
    write_json(
        folder / f"{prefix}run.json",
        {
            "adaptarm_version": result.version,
            "controller": result.controller,
            "torque_limit": None
            if torque_limit is None
            else [
                float(v) if math.isfinite(v) else None
                for v in np.asarray(torque_limit, float).tolist()
            ],
            "solver": result.solver,
            "set": [s.record() for s in settings],
        },
    )
    header, table = result.columns()
    write_csv(folder / f"{prefix}timeseries.csv", header, table)
    if plots:
        from adaptarm import plots as _plots

        _plots.run_figures(
            result, folder, prefix=prefix, fmt=fmt, tau_limit=torque_limit, pool=pool
        )
    return metrics
