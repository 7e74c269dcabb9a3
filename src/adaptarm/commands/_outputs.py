"""Writers shared by the subcommands: metrics.json, timeseries.csv and figures of one run."""

from __future__ import annotations

from pathlib import Path

from adaptarm.io import write_csv, write_json


def write_run(folder: Path, result, *, plots: bool = True, prefix: str = "") -> dict:
    """Write ``metrics.json``, ``timeseries.csv``, ``scenario.json`` (the validated scenario),
    ``run.json`` (version, controller gains, solver statistics) and the figures of ``result``."""
    metrics = result.metrics()
    write_json(folder / f"{prefix}metrics.json", metrics)
    if result.scenario is not None:  # what made the run: it reruns unchanged
        write_json(folder / f"{prefix}scenario.json", result.scenario)
    write_json(folder / f"{prefix}run.json", {
        "adaptarm_version": result.version,
        "controller": result.controller,
        "solver": result.solver,
    })
    header, table = result.columns()
    write_csv(folder / f"{prefix}timeseries.csv", header, table)
    if plots:
        from adaptarm import plots as _plots

        _plots.run_figures(result, folder, prefix=prefix)
    return metrics
