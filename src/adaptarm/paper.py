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


def run_paper(duration: float | None = None, *, scenarios: dict | None = None, done=None) -> dict:
    """Simulate both runs (``scenarios``: those of :func:`paper_scenarios`, default made from
    ``duration``); returns {"adaptive": Result, "non_adaptive": Result}.

    ``done``: called as ``done(name, result)`` as soon as each run is simulated, before the
    next one starts (``adaptarm paper`` hands the run's figures to its figure workers there,
    so that they are drawn while the next run is simulated)."""
    from .runner import simulate

    scenarios = paper_scenarios(duration) if scenarios is None else scenarios
    results = {}
    for name, scn in scenarios.items():
        results[name] = simulate(scn)
        if done is not None:
            done(name, results[name])
    return results


#: the study's further figures: file -> (run, kind, caption, title; None: the figure's own)
FURTHER_FIGURES = {
    "lyapunov.png": (
        "adaptive",
        "lyapunov",
        "Lyapunov function V(t) of Eq. (A1), adaptive run",
        None,
    ),
    "parameter_distance_adaptive.png": (
        "adaptive",
        "parameter_distance",
        "each row's distance ||P_hat_i - M(A_hat A^-1) P_i|| / ||M(A_hat A^-1) P_i||, adaptive",
        "Parameter estimates, adaptive: distance to the target",
    ),
    "error_adaptive.png": ("adaptive", "error", "|e(t)|, adaptive", "Tracking error, adaptive"),
    "error_non_adaptive.png": (
        "non_adaptive",
        "error",
        "|e(t)|, non-adaptive",
        "Tracking error, non-adaptive",
    ),
}

_ALL_FIGURES = {
    **{f: (run, kind) for f, (run, kind, _) in PAPER_FIGURES.items()},
    **{f: (run, kind) for f, (run, kind, _, _) in FURTHER_FIGURES.items()},
}


def figure_jobs(name: str, result) -> list[tuple]:
    """The figures of run ``name`` of the study (:data:`PAPER_FIGURES`,
    :data:`FURTHER_FIGURES`), as ``(kind, data, file, caption, kwargs)`` of
    :func:`adaptarm.plots.draw`, the longest to draw first (:data:`adaptarm.plots.DRAWN_FIRST`)."""
    from . import plots as P
    from . import style as S

    lim = S.torque_limit(result)
    if lim is None:  # inf: no limit (no job looks for one again)
        lim = np.full(result.dof, np.inf)
    jobs = [
        (kind, result, fname, caption, {"title": caption, "tau_limit": lim})
        for fname, (run, kind, caption) in PAPER_FIGURES.items()
        if run == name
    ]
    for fname, (run, kind, caption, title) in FURTHER_FIGURES.items():
        if run != name:
            continue
        kw = {"tau_limit": lim} if title is None else {"title": title, "tau_limit": lim}
        jobs.append((kind, {name: result} if kind == "lyapunov" else result, fname, caption, kw))
    return sorted(jobs, key=lambda job: job[0] not in P.DRAWN_FIRST)


def submit_figures(folder: Path, name: str, result, *, fmt: str = "png", pool) -> dict:
    """Hand the figures of run ``name`` (:func:`figure_jobs`) to ``pool`` (a
    :class:`~adaptarm.figure_pool.FigurePool`); returns file -> (job, caption)."""
    from . import plots as P

    return {
        fname: (pool.submit(P.draw, kind, data, Path(folder) / fname, fmt, **kw), caption)
        for kind, data, fname, caption, kw in figure_jobs(name, result)
    }


def paper_figures(
    folder: Path, results: dict, *, fmt: str = "png", pool=None, submitted: dict | None = None
) -> dict[str, str]:
    """Figures 1-7 of the study, V(t), each run's |e(t)| and the adaptive run's parameter
    distance, in format ``fmt`` (:data:`adaptarm.style.FORMATS`), drawn by ``pool`` (a
    :class:`~adaptarm.figure_pool.FigurePool`; default one after the other, here); returns
    file -> caption, in the order of :data:`PAPER_FIGURES` and :data:`FURTHER_FIGURES`.

    ``submitted``: the figures already handed to ``pool`` (file -> (job, caption), of
    :func:`submit_figures`); the others are submitted here."""
    from .figure_pool import FigurePool, wait_all

    own = pool is None
    pool = FigurePool(enabled=False) if own else pool
    pending = dict(submitted or {})
    try:
        started = {_ALL_FIGURES[f][0] for f in pending}
        for name, res in results.items():
            if name not in started:
                pending.update(submit_figures(folder, name, res, fmt=fmt, pool=pool))
        order = [f for f in _ALL_FIGURES if f in pending]
        names = wait_all([pending[f][0] for f in order])
    finally:
        if own:
            pool.close()
    return {name: pending[f][1] for name, f in zip(names, order, strict=True)}


def write_paper(
    folder: Path,
    results: dict,
    *,
    plots: bool = True,
    fmt: str = "png",
    pool=None,
    settings=(),
    submitted: dict | None = None,
) -> dict:
    """Write figures (in format ``fmt``, drawn by ``pool``: :func:`paper_figures`; those of
    ``submitted`` already handed to it), metrics.json, time series and report.md of the
    study into ``folder``.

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
        figures = paper_figures(folder, results, fmt=fmt, pool=pool, submitted=submitted)
    write_text(
        folder / "report.md", paper_report(results, metrics, figures, settings=metrics["set"])
    )
    return metrics
