"""The paper's Section 4 study: the two-link arm with A = 0.6 I and A_hat = I, run without and
with adaptation (Figs. 1-7), as data, figures and a report."""

from __future__ import annotations

import copy
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .scenario import Scenario, load_scenario, read_toml

#: figure file -> (run, kind, caption)
PAPER_FIGURES = {
    "fig1_position_non_adaptive.png": (
        "non_adaptive",
        "position",
        "Fig. 1: positions, non-adaptive",
    ),
    "fig2_velocity_non_adaptive.png": (
        "non_adaptive",
        "velocity",
        "Fig. 2: velocities, non-adaptive",
    ),
    "fig3_control_non_adaptive.png": (
        "non_adaptive",
        "torque",
        "Fig. 3: control torques, non-adaptive",
    ),
    "fig4_position_adaptive.png": ("adaptive", "position", "Fig. 4: positions, adaptive"),
    "fig5_velocity_adaptive.png": ("adaptive", "velocity", "Fig. 5: velocities, adaptive"),
    "fig6_control_adaptive.png": ("adaptive", "torque", "Fig. 6: control torques, adaptive"),
    "fig7_parameters_adaptive.png": (
        "adaptive",
        "parameters",
        "Fig. 7: parameter estimates, adaptive",
    ),
}


def paper_scenario_path() -> Path:
    """The packaged scenario file of the paper's study (adaptive run)."""
    return Path(str(resources.files("adaptarm") / "scenarios" / "paper.toml"))


def paper_scenarios(duration: float | None = None, *, edit=None) -> dict[str, Scenario]:
    """The two runs of Section 4: ``adaptive`` (Eqs. 17, 23) and ``non_adaptive`` (Sec. 4.2).

    ``edit``: a function applied to the packaged scenario's tables (after ``duration``) before
    the non-adaptive run is made from them (``adaptarm paper --set``): both runs share the
    change, and the non-adaptive run then drops ``controller.gamma`` and sets its law."""
    raw = read_toml(paper_scenario_path())
    if duration is not None:
        raw["simulation"]["duration"] = float(duration)
    if edit is not None:
        raw = edit(raw)
    non = copy.deepcopy(raw)
    if isinstance(non.get("controller"), dict):  # (else the adaptive run's error says why)
        non["controller"]["law"] = "non-adaptive"
        non["controller"].pop("gamma", None)
    return {
        "adaptive": load_scenario(raw),
        "non_adaptive": load_scenario(non),
    }


def run_paper(duration: float | None = None, *, scenarios: dict | None = None) -> dict:
    """Simulate both runs (``scenarios``: those of :func:`paper_scenarios`, default made from
    ``duration``); returns {"adaptive": Result, "non_adaptive": Result}."""
    from .runner import simulate

    scenarios = paper_scenarios(duration) if scenarios is None else scenarios
    return {name: simulate(scn) for name, scn in scenarios.items()}


def paper_figures(folder: Path, results: dict, *, fmt: str = "png", pool=None) -> dict[str, str]:
    """Figures 1-7 of the study, V(t), each run's |e(t)| and the adaptive run's parameter
    distance, in format ``fmt`` (:data:`adaptarm.style.FORMATS`), drawn by ``pool`` (a
    :class:`~adaptarm.figure_pool.FigurePool`; default one after the other, here); returns
    file -> caption."""
    from . import plots as P
    from . import style as S
    from .figure_pool import FigurePool, wait_all

    limits = {}
    for name, res in results.items():  # inf: no limit (no job looks for one again)
        lim = S.torque_limit(res)
        limits[name] = lim if lim is not None else np.full(res.dof, np.inf)
    jobs = [
        (kind, results[run], fname, caption, {"title": caption, "tau_limit": limits[run]})
        for fname, (run, kind, caption) in PAPER_FIGURES.items()
    ]
    adaptive = results["adaptive"]
    jobs += [
        (
            "lyapunov",
            {"adaptive": adaptive},
            "lyapunov.png",
            "Lyapunov function V(t) of Eq. (A1), adaptive run",
            {"tau_limit": limits["adaptive"]},
        ),
        (
            "parameter_distance",
            adaptive,
            "parameter_distance_adaptive.png",
            "each row's distance ||P_hat_i - M(A_hat A^-1) P_i|| / ||M(A_hat A^-1) P_i||, adaptive",
            {
                "title": "Parameter estimates, adaptive: distance to the target",
                "tau_limit": limits["adaptive"],
            },
        ),
        (
            "error",
            adaptive,
            "error_adaptive.png",
            "|e(t)|, adaptive",
            {"title": "Tracking error, adaptive", "tau_limit": limits["adaptive"]},
        ),
        (
            "error",
            results["non_adaptive"],
            "error_non_adaptive.png",
            "|e(t)|, non-adaptive",
            {"title": "Tracking error, non-adaptive", "tau_limit": limits["non_adaptive"]},
        ),
    ]
    own = pool is None
    pool = FigurePool(enabled=False) if own else pool
    try:
        names = wait_all(
            [
                pool.submit(P.draw, kind, data, Path(folder) / fname, fmt, **kw)
                for kind, data, fname, _, kw in jobs
            ]
        )
    finally:
        if own:
            pool.close()
    return {name: caption for name, (_, _, _, caption, _) in zip(names, jobs, strict=True)}


def write_paper(
    folder: Path, results: dict, *, plots: bool = True, fmt: str = "png", pool=None, settings=()
) -> dict:
    """Write figures (in format ``fmt``, drawn by ``pool``: :func:`paper_figures`),
    metrics.json, time series and report.md of the study into ``folder``.

    ``settings``: the changes made to the packaged scenario (``adaptarm paper --set``), each
    with ``record()`` giving ``{"key", "value"}``; listed in metrics.json's ``set`` and in
    report.md."""
    from .analysis.metrics import annotate_metrics
    from .io import write_csv, write_json, write_text
    from .report import paper_report

    folder = Path(folder)
    metrics: dict[str, Any] = {
        "study": "paper Section 4: two-link arm, A = diag(0.6, 0.6), A_hat = I",
        "runs": {name: annotate_metrics(res.metrics(), res) for name, res in results.items()},
    }
    metrics["comparison"] = {
        "rms_error_ratio_adaptive_over_non_adaptive": [
            a / b if b else None
            for a, b in zip(
                metrics["runs"]["adaptive"]["rms_error"],
                metrics["runs"]["non_adaptive"]["rms_error"],
                strict=True,
            )
        ]
    }
    metrics["units"] = {"rms_error_ratio_adaptive_over_non_adaptive": "1 (per joint)"}
    metrics["set"] = [s.record() for s in settings]
    write_json(folder / "metrics.json", metrics)
    for name, res in results.items():
        header, table = res.columns()
        write_csv(folder / f"timeseries_{name}.csv", header, table)
    figures = {}
    if plots:
        figures = paper_figures(folder, results, fmt=fmt, pool=pool)
    write_text(
        folder / "report.md", paper_report(results, metrics, figures, settings=metrics["set"])
    )
    return metrics
