"""Figures of a run and of the paper's Section 4 study (Matplotlib; the look of
:mod:`adaptarm.style`).

Every time plot marks the run's events (:func:`adaptarm.style.mark_run`: a payload change, a
step or ramp of A, where the desired motion comes to rest) and shades where a torque limit is
hit; every axis says its unit; series are thinned for drawing to two points per pixel column
(:func:`adaptarm.style.thin`), and each figure is laid out with fixed margins and drawn once,
when it is saved (:func:`adaptarm.style.save`, PNG, SVG or PDF).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import style as S


@S.styled
def _joint_plot(result, actual, desired, quantity: str, unit: str, title: str, *, tau_limit=None):
    n = actual.shape[1]
    fig, axes = S.figure(n, 1, row_height=1.9, sharex=True, title=title)
    for i, ax in enumerate(axes[:, 0]):
        S.plot(ax, result.t, actual[:, i], color="C0", label=f"joint {i + 1}")
        if desired is not None:
            S.plot(ax, result.t, desired[:, i], "--", color="0.35", lw=1.1, label="desired")
        ax.set_ylabel(S.label(quantity.format(i=i + 1), unit))
    S.mark_run(axes[:, 0], result, tau_limit=tau_limit, per_joint=True)
    for ax in axes[:, 0]:
        ax.legend(loc="best")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 0].set_xlim(result.t[0], result.t[-1])
    return fig


def position_figure(result, title="Joint positions", *, tau_limit=None):
    """q_i(t) against q_d,i(t), rad."""
    return _joint_plot(result, result.q, result.q_d, "q{i}", "rad", title, tau_limit=tau_limit)


def velocity_figure(result, title="Joint velocities", *, tau_limit=None):
    """q'_i(t) against q_d,i'(t), rad/s."""
    return _joint_plot(result, result.qd, result.qd_d, "q{i}'", "rad/s", title, tau_limit=tau_limit)


def torque_figure(result, title="Control torques", *, tau_limit=None):
    """tau_i(t), N m; shaded where tau_i is at its limit."""
    return _joint_plot(result, result.tau, None, "τ{i}", "N m", title, tau_limit=tau_limit)


@S.styled
def error_figure(result, title="Tracking error", *, tau_limit=None):
    """|e_i(t)| on a log scale, rad."""
    fig, axes = S.figure(1, 1, row_height=2.8, title=title)
    ax = axes[0, 0]
    for i in range(result.dof):
        S.plot(ax, result.t, np.abs(result.e[:, i]) + 1e-16, label=f"|e{i + 1}|")
    S.log_axis(ax)
    S.mark_run([ax], result, tau_limit=tau_limit)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|e| [rad]")
    ax.set_xlim(result.t[0], result.t[-1])
    ax.legend(loc="best", ncol=2 if result.dof > 3 else 1)
    return fig


#: above this many parameters, the estimates are shown as each row's distance to its target
MAX_PANELS = 16


def _excited_rows(result):
    """(N, n) bool where the window ending at t excites each row's parameters
    (:mod:`adaptarm.analysis.excitation`, from the drift monitor or the run's scenario), and
    the row of each parameter; (None, None) where neither is known."""
    sizes = tuple(result.block_sizes)
    model = None
    scn = result.scenario
    if scn and "robot" in scn and "controller" in scn:
        from .errors import AdaptarmError
        from .scenario import build_model, friction_model

        try:
            model = build_model(scn["robot"])
            if scn["controller"].get("friction"):
                model = friction_model(model, scn["plant"])
        except (AdaptarmError, KeyError):
            model = None
        if model is not None and (
            model.n_parameters != result.n_parameters or model.dof != result.dof
        ):
            model = None
    if sum(sizes) != result.n_parameters and model is not None:
        sizes = tuple(blk.stop - blk.start for blk in model.blocks)
    if sum(sizes) != result.n_parameters:
        return None, None
    rows = [i for i, m in enumerate(sizes) for _ in range(m)]
    if "excited" in result.extra:
        return np.asarray(result.extra["excited"]) > 0.5, rows
    if model is None:
        return None, None
    from .analysis.excitation import excitation

    return excitation(result, model).excited, rows


def _shade_excited(ax, t, flags, label: bool) -> None:
    from .analysis.excitation import spans_of

    for k, (a, b) in enumerate(spans_of(t, flags)):
        ax.axvspan(
            a,
            b,
            color="C2",
            alpha=0.12,
            lw=0,
            label="row excited (window)" if label and k == 0 else None,
        )


def _broken(t, y, at):
    """``(t, y)`` with a NaN row inserted at ``at`` (no segment drawn across it)."""
    if at is None or not (t[0] < at <= t[-1]):
        return t, y
    k = int(np.searchsorted(t, at))
    gap = np.full((1,) + y.shape[1:], np.nan)
    return np.insert(t, k, at), np.concatenate((y[:k], gap, y[k:]))


@S.styled
def parameter_figure(result, title="Parameter estimates", *, tau_limit=None):
    """P_hat_j(t) with the limit M(A_hat A^-1) P of Eq. (24) dashed and the true P dotted
    (piecewise after a payload change), in the parameter's unit where it is known; shaded
    where the motion excites the row of P_hat_j over the window ending at t
    (:mod:`adaptarm.analysis.excitation`), so where the estimate can be identified at all.

    For models with more than ``MAX_PANELS`` parameters (URDF robots), the figure of
    :func:`parameter_distance_figure`: per row the normalised distance to the target.
    """
    p = result.n_parameters
    if p > MAX_PANELS:
        if title == "Parameter estimates":
            title = "Parameter estimates: distance to the target"
        return parameter_distance_figure(result, title=title, tau_limit=tau_limit)
    excited, row = _excited_rows(result)
    cols = 2 if p > 4 else 1
    rows = int(np.ceil(p / cols))
    fig, axes = S.figure(
        rows, cols, width=9.8 if cols == 2 else 7.0, row_height=1.45, sharex=True, title=title
    )
    robot = S.robot_name(result)
    events = S.run_events(result)
    hits = S.hits_of(result, tau_limit)
    change = result.parameter_change_at
    for j in range(rows * cols):
        ax = axes[j % rows, j // rows]
        if j >= p:
            ax.set_visible(False)
            continue
        S.plot(ax, result.t, result.P_hat[:, j], color="C0", label="estimate")
        if excited is not None and row is not None:
            _shade_excited(ax, result.t, excited[:, row[j]], label=j == 0)
        if np.isfinite(result.target_parameters[j]) and change is not None:
            # a payload change: the truth is piecewise constant
            tt = np.array([result.t[0], change, change, result.t[-1]])
            for get, style in (
                (result.target_parameters_at, dict(ls="--", color="C1")),
                (result.true_parameters_at, dict(ls=":", color="0.3")),
            ):
                v = get(tt)[:, j]
                v[1] = np.nan  # no vertical segment: the target switches, not the estimate
                ax.plot(
                    tt,
                    v,
                    lw=1.1,
                    label="M(A_hat A^-1) P" if style["color"] == "C1" else "true P",
                    **style,
                )
        elif np.isfinite(result.target_parameters[j]):
            ax.axhline(
                result.target_parameters[j], ls="--", color="C1", lw=1.1, label="M(A_hat A^-1) P"
            )
            ax.axhline(result.true_parameters[j], ls=":", color="0.3", lw=1.1, label="true P")
        unit = S.parameter_unit(result.parameter_names[j], robot)
        ax.set_ylabel(S.label(result.parameter_names[j], unit))
        S.mark_events(ax, events, hits, legend=j == 0)
        if j == 0:
            ax.legend(loc="best", fontsize=7.5)
    for c in range(cols):
        last = min(rows - 1, p - 1 - c * rows)
        if last >= 0:
            axes[last, c].set_xlabel("t [s]")
            axes[last, c].xaxis.set_tick_params(labelbottom=True)
    axes[0, 0].set_xlim(result.t[0], result.t[-1])
    return fig


def parameter_distance(result) -> tuple[np.ndarray, list[int]]:
    """Per row i, ||P_hat_i(t) - target_i(t)|| / ||target_i(t)|| (target M(A_hat A^-1) P of
    Eq. 24, piecewise after a payload change), shape (N, n), and the rows it is defined for
    (a known, non-zero target)."""
    target = result.target_parameters_at(result.t)
    sizes = tuple(result.block_sizes)
    if sum(sizes) != result.n_parameters:
        sizes = (result.n_parameters,)
    out = np.full((result.t.size, len(sizes)), np.nan)
    rows, start = [], 0
    for i, m in enumerate(sizes):
        sl = slice(start, start + m)
        start += m
        tg = target[:, sl]
        if not np.all(np.isfinite(tg)):
            continue
        norm = np.linalg.norm(tg, axis=1)
        if not np.all(norm > 0):
            continue
        out[:, i] = np.linalg.norm(result.P_hat[:, sl] - tg, axis=1) / norm
        rows.append(i)
    return out, rows


@S.styled
def parameter_distance_figure(
    result, title="Parameter estimates: distance to the target", *, tau_limit=None
):
    """Per row i of Eq. (7), ||P_hat_i - target_i|| / ||target_i|| over time (log scale),
    target_i = M(A_hat A^-1) P of Eq. (24) for that row's block; after a payload change the
    distance is to the new target and its line starts again there (the step is the target's,
    not the estimate's). Readable at any number of parameters: one line per joint row."""
    dist, rows = parameter_distance(result)
    fig, axes = S.figure(
        1, 1, width=9.4, row_height=3.4, title=title, margin={"right": 2.6}
    )  # the legend beside the axes
    ax = axes[0, 0]
    sizes = tuple(result.block_sizes) or (result.n_parameters,)
    t, d = _broken(np.asarray(result.t), dist, result.parameter_change_at)
    for i in rows:
        m = sizes[i] if i < len(sizes) else result.n_parameters
        S.plot(
            ax,
            t,
            np.maximum(d[:, i], 1e-16),
            color=f"C{i % 10}",
            ls="-" if i < 10 else "--",
            label=f"row {i + 1} ({m} parameters)",
        )
    if not rows:
        ax.text(
            0.5,
            0.5,
            "no target known (the run has no true model)",
            transform=ax.transAxes,
            ha="center",
            va="center",
        )
    else:
        S.log_axis(ax)
    S.mark_run([ax], result, tau_limit=tau_limit)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖P̂ᵢ − M(Â A⁻¹) Pᵢ‖ / ‖M(Â A⁻¹) Pᵢ‖ [1]")
    ax.set_xlim(result.t[0], result.t[-1])
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8.5)
    return fig


@S.styled
def lyapunov_figure(results: dict, title="Lyapunov function V(t), Eq. (A1)", *, tau_limit=None):
    """V(t), J, of each run that has one (adaptive runs), with each run's events; a payload
    change is marked where V jumps (from there V measures the distance to the new truth: the
    step is expected, and metrics.json's ``lyapunov.max_increase`` leaves it out)."""
    fig, axes = S.figure(1, 1, row_height=2.8, title=title)
    ax = axes[0, 0]
    first = True
    for label, res in results.items():
        if np.all(np.isfinite(res.V)):
            (line,) = S.plot(ax, res.t, res.V, label=label)
            at = getattr(res, "parameter_change_at", None)
            if at is not None:
                ax.axvline(
                    at,
                    color=line.get_color(),
                    ls=":",
                    lw=1.4,
                    label=f"payload change at t = {at:g} s (V jumps: new truth)",
                )
            events = [e for e in S.run_events(res) if e.kind != "payload"]
            S.mark_events(ax, events, S.hits_of(res, tau_limit), legend=first)
            first = False
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [J]")
    ax.legend(loc="best")
    return fig


def save(fig, path: Path, fmt: str | None = None) -> Path:
    """Save a figure (PNG, or ``fmt``: :data:`adaptarm.style.FORMATS`) and close it."""
    return S.save(fig, path, fmt)


def _drift_figure(result, **_):
    from .analysis.drift import plot_drift

    return plot_drift(result)


#: the figures :func:`draw` makes, by name
MAKERS = {
    "position": position_figure,
    "velocity": velocity_figure,
    "torque": torque_figure,
    "error": error_figure,
    "parameters": parameter_figure,
    "parameter_distance": parameter_distance_figure,
    "lyapunov": lyapunov_figure,
    "drift_monitor": _drift_figure,
}


def draw(maker: str, data, path, fmt: str | None = None, **kwargs) -> str:
    """Make the figure ``MAKERS[maker](data, **kwargs)`` and save it to ``path`` (format
    ``fmt``); returns the name of the file written. A job of
    :class:`adaptarm.figure_pool.FigurePool`: every argument pickles."""
    return save(MAKERS[maker](data, **kwargs), path, fmt).name


#: the figure kinds that take longest to draw (one panel per parameter), handed to a figure
#: pool's workers first, so that they end together
DRAWN_FIRST = ("parameters",)


def run_figures(
    result, folder: Path, prefix: str = "", *, fmt: str = "png", tau_limit=None, pool=None
) -> list[str]:
    """The standard figures of one run, written into ``folder`` in format ``fmt``; returns
    the file names. ``tau_limit``: the plant's torque limits (default: the scenario's);
    ``pool``: a :class:`~adaptarm.figure_pool.FigurePool` that draws them side by side
    (default: one after the other, here)."""
    from .figure_pool import FigurePool, wait_all

    folder = Path(folder)
    S.check_format(fmt)
    if tau_limit is None:
        tau_limit = S.torque_limit(result)
    if tau_limit is None:  # none: said so, so that no job looks for the robot's own again
        tau_limit = np.full(result.dof, np.inf)
    kw = {"tau_limit": tau_limit}
    jobs = [
        ("position", result, kw),
        ("velocity", result, kw),
        ("torque", result, kw),
        ("error", result, kw),
        ("parameters", result, kw),
    ]
    if result.n_parameters <= MAX_PANELS:  # the per-parameter figure, and each row's distance
        jobs.append(("parameter_distance", result, kw))
    if np.all(np.isfinite(result.V)):
        jobs.append(("lyapunov", {result.controller.get("law", "run"): result}, kw))
    if "drift_ratio" in result.extra:  # input-scaling drift monitor (analysis/drift.py)
        jobs.append(("drift_monitor", result, {}))
    own = pool is None
    pool = FigurePool(enabled=False) if own else pool
    try:
        # the longest to draw handed out first (the workers end together); the names come
        # back in the figures' own order
        order = sorted(range(len(jobs)), key=lambda j: jobs[j][0] not in DRAWN_FIRST)
        submitted = {}
        for j in order:
            key, data, k = jobs[j]
            submitted[j] = pool.submit(draw, key, data, folder / f"{prefix}{key}.{fmt}", fmt, **k)
        return wait_all([submitted[j] for j in range(len(jobs))])
    finally:
        if own:
            pool.close()
