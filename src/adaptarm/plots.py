"""Figures of a run and of the paper's Section 4 study (Matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _joint_plot(t, actual, desired, ylabel: str, title: str):
    n = actual.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.2 * n + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, actual[:, i], label=f"joint {i + 1}")
        if desired is not None:
            ax.plot(t, desired[:, i], "--", color="0.4", label="desired")
        ax.set_ylabel(ylabel.format(i=i + 1))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def position_figure(result, title="Joint positions"):
    """q_i(t) against q_d,i(t)."""
    return _joint_plot(result.t, result.q, result.q_d, "q{i} [rad]", title)


def velocity_figure(result, title="Joint velocities"):
    """q'_i(t) against q_d,i'(t)."""
    return _joint_plot(result.t, result.qd, result.qd_d, "q{i}' [rad/s]", title)


def torque_figure(result, title="Control torques"):
    """tau_i(t)."""
    return _joint_plot(result.t, result.tau, None, "tau{i} [N m]", title)


def error_figure(result, title="Tracking error"):
    """|e_i(t)| on a log scale."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i in range(result.dof):
        ax.semilogy(result.t, np.abs(result.e[:, i]) + 1e-16, label=f"|e{i + 1}|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|e| [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


#: above this many parameters, estimates are drawn one panel per joint block (ratios)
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
        if model is not None and (model.n_parameters != result.n_parameters
                                  or model.dof != result.dof):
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
        ax.axvspan(a, b, color="C2", alpha=0.12, lw=0,
                   label="row excited (window)" if label and k == 0 else None)


def parameter_figure(result, title="Parameter estimates"):
    """P_hat_j(t) with the limit M(A_hat A^-1) P of Eq. (24) dashed and the true P dotted;
    shaded where the motion excites the row of P_hat_j over the window ending at t
    (:mod:`adaptarm.analysis.excitation`), so where the estimate can be identified at all.

    For models with more than ``MAX_PANELS`` parameters (URDF robots), one panel per joint
    block shows P_hat_j / (M(A_hat A^-1) P)_j for every parameter of that block, which tends
    to 1 under persistent excitation.
    """
    p = result.n_parameters
    excited, row = _excited_rows(result)
    if p > MAX_PANELS and sum(result.block_sizes) == p:
        return _block_parameter_figure(result, title, excited)
    cols = 2 if p > 4 else 1
    rows = int(np.ceil(p / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(7 * cols / 1.4, 1.6 * rows + 0.8), sharex=True,
                             squeeze=False)
    for j in range(rows * cols):
        ax = axes[j % rows, j // rows]
        if j >= p:
            ax.set_visible(False)
            continue
        ax.plot(result.t, result.P_hat[:, j], label="estimate")
        if excited is not None and row is not None:
            _shade_excited(ax, result.t, excited[:, row[j]], label=j == 0)
        if np.isfinite(result.target_parameters[j]) and result.parameter_change_at is not None:
            # a payload change: the truth is piecewise constant
            ax.plot(result.t, result.target_parameters_at(result.t)[:, j], ls="--", color="C1",
                    lw=1, label="M(A_hat A^-1) P")
            ax.plot(result.t, result.true_parameters_at(result.t)[:, j], ls=":", color="0.3",
                    lw=1, label="true P")
        elif np.isfinite(result.target_parameters[j]):
            ax.axhline(result.target_parameters[j], ls="--", color="C1", lw=1,
                       label="M(A_hat A^-1) P")
            ax.axhline(result.true_parameters[j], ls=":", color="0.3", lw=1, label="true P")
        ax.set_ylabel(result.parameter_names[j])
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _block_parameter_figure(result, title, excited=None):
    n = result.dof
    target = result.target_parameters
    sizes = result.block_sizes
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.5 * n + 0.8), sharex=True, squeeze=False)
    start = 0
    for i, ax in enumerate(axes[:, 0]):
        idx = [j for j in range(start, start + sizes[i]) if abs(target[j]) > 1e-9]
        start += sizes[i]
        if idx and np.all(np.isfinite(target[idx])):
            ref = target[idx]
            if result.parameter_change_at is not None:  # relative to the piecewise truth
                ref = result.target_parameters_at(result.t)[:, idx]
                ref = np.where(np.abs(ref) > 1e-9, ref, np.nan)
            ax.plot(result.t, result.P_hat[:, idx] / ref, lw=0.7)
            ax.axhline(1.0, ls="--", color="0.3", lw=1)
        if excited is not None:
            _shade_excited(ax, result.t, excited[:, i], label=i == 0)
        ax.set_ylabel(f"row {i + 1}")
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("P_hat / M(A_hat A^-1) P, one line per parameter", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def lyapunov_figure(results: dict, title="Lyapunov function V(t), Eq. (A1)"):
    """V(t) of each run that has one (adaptive runs); a payload change is marked where V
    jumps (from there V measures the distance to the new truth: the step is expected, and
    metrics.json's ``lyapunov.max_increase`` leaves it out)."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for label, res in results.items():
        if np.all(np.isfinite(res.V)):
            line, = ax.plot(res.t, res.V, label=label)
            at = getattr(res, "parameter_change_at", None)
            if at is not None:
                ax.axvline(at, color=line.get_color(), ls=":", lw=1.0,
                           label=f"payload change at t = {at:g} s (V jumps: new truth)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [J]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def save(fig, path: Path) -> None:
    """Save a figure as PNG and close it."""
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_figures(result, folder: Path, prefix: str = "") -> list[str]:
    """The standard figures of one run, written into ``folder``; returns the file names."""
    folder = Path(folder)
    names = []
    figs = {
        "position": position_figure(result),
        "velocity": velocity_figure(result),
        "torque": torque_figure(result),
        "error": error_figure(result),
        "parameters": parameter_figure(result),
    }
    if np.all(np.isfinite(result.V)):
        figs["lyapunov"] = lyapunov_figure({result.controller.get("law", "run"): result})
    if "drift_ratio" in result.extra:  # input-scaling drift monitor (analysis/drift.py)
        from .analysis.drift import plot_drift

        figs["drift_monitor"] = plot_drift(result)
    for key, fig in figs.items():
        name = f"{prefix}{key}.png"
        save(fig, folder / name)
        names.append(name)
    return names
