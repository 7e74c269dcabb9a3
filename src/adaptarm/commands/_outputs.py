"""Writers shared by the subcommands: metrics.json, timeseries.csv and figures of one run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from adaptarm.io import write_csv, write_json


def write_run(folder: Path, result, *, plots: bool = True, prefix: str = "",
              torque_limit=None, fmt: str = "png", pool=None) -> dict:
    """Write ``metrics.json`` (with the ``units`` of its entries), ``timeseries.csv``,
    ``scenario.json`` (the validated scenario),
    ``run.json`` (version, controller gains, the plant's ``torque_limit``, solver statistics)
    and the figures of ``result``. ``torque_limit``: the limit the plant saturated tau to
    (:func:`adaptarm.scenario.torque_limit_of`), written per joint (null: that joint had none),
    or null for none. ``fmt``: the figures' format (png, svg or pdf); ``pool``: a
    :class:`~adaptarm.figure_pool.FigurePool` that draws them side by side."""
    from adaptarm.analysis.metrics import annotate_metrics

    metrics = annotate_metrics(result.metrics(), result)
    write_json(folder / f"{prefix}metrics.json", metrics)
    if result.scenario is not None:  # what made the run: it reruns unchanged
        write_json(folder / f"{prefix}scenario.json", result.scenario)
    write_json(folder / f"{prefix}run.json", {
        "adaptarm_version": result.version,
        "controller": result.controller,
        "torque_limit": None if torque_limit is None else [
            float(v) if math.isfinite(v) else None for v in np.asarray(torque_limit, float).tolist()
        ],
        "solver": result.solver,
    })
    header, table = result.columns()
    write_csv(folder / f"{prefix}timeseries.csv", header, table)
    if plots:
        from adaptarm import plots as _plots

        _plots.run_figures(result, folder, prefix=prefix, fmt=fmt, tau_limit=torque_limit,
                           pool=pool)
    return metrics
