r"""Input-scaling drift monitor: actuator gains estimated online from the row-decoupled P_hat.

The row decoupling of Eq. (7) keeps one copy of a shared physical parameter per row that sees
it. Under persistent excitation P_hat -> M(A_hat A^-1) P (Eq. 24): the copy of parameter pi in
row i tends to (ahat_i / a_i) pi. For two copies, P_hat_j in row i and P_hat_k in row l,

.. math:: \frac{\hat P_j}{\hat P_k} \to \frac{\hat a_i / a_i}{\hat a_l / a_l}
          \quad\Longrightarrow\quad
          \frac{a_l}{a_i} \approx \frac{\hat P_j}{\hat P_k}\,\frac{\hat a_l}{\hat a_i},

which needs neither P nor A. With several shared parameters (the two-link arm has three:
P2/P6, P3/P7, P5/P8) the log-ratios log(a_l / a_i) of all pairs are combined by least squares
with log a_1 = 0, which gives a_i / a_1 for every joint connected to joint 1 by shared copies.
With a nominal P (a guess of the truth) each block alone gives c_i = ahat_i / a_i by least
squares, c_i = <P_i, P_hat_i> / <P_i, P_i>, hence an estimate of each a_i.

The estimates rest on the convergence of Eq. (24), so they need persistent excitation and time:
early in a run, on a trajectory that does not excite every parameter, or with a leakage
(sigma, e-modification) that pulls P_hat towards P_hat(0), they are biased.

A joint is flagged when its estimated ratio a_i / a_1 differs from the expected one (by default
the controller's belief ahat_i / ahat_1) by more than ``tolerance`` (relative); with a nominal
P, also when a_i differs from ahat_i by more than ``tolerance``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..models.base import RobotModel

DEFAULTS = {"enabled": True, "tolerance": None, "expected_ratio": None, "nominal_parameters": None}


def _row_of(model: RobotModel, j: int) -> int:
    for i, blk in enumerate(model.blocks):
        if blk.start <= j < blk.stop:
            return i
    raise ValueError(f"parameter index {j} is in no block")


def shared_pairs(model: RobotModel) -> list[tuple[int, int, int, int]]:
    """(j, k, i, l): copy j in row i and copy k in row l (i != l) of one physical parameter."""
    pairs = []
    for group in model.shared_parameters:
        first = group[0]
        for other in group[1:]:
            i, l = _row_of(model, first), _row_of(model, other)
            if i != l:
                pairs.append((first, other, i, l))
    return pairs


def ratio_estimate(P_hat: np.ndarray, model: RobotModel, A_hat) -> np.ndarray:
    """Estimates of a_i / a_1 from the shared copies in P_hat, Eq. (24).

    Parameters
    ----------
    P_hat : ndarray, shape (N, p) or (p,)
    model : RobotModel
        Gives ``blocks`` and ``shared_parameters``.
    A_hat : array_like, shape (n,)
        The controller's fixed guess of A.

    Returns
    -------
    ndarray, shape (N, n) (or (n,))
        Column 0 is 1; NaN where a joint is not linked to joint 1 by copies with a positive ratio.
    """
    P_hat = np.asarray(P_hat, float)
    single = P_hat.ndim == 1
    P_hat = np.atleast_2d(P_hat)
    N, n = P_hat.shape[0], model.dof
    A_hat = np.broadcast_to(np.asarray(A_hat, float), (n,))
    pairs = shared_pairs(model)
    out = np.full((N, n), np.nan)
    out[:, 0] = 1.0
    if not pairs:
        return out[0] if single else out
    B = np.zeros((len(pairs), n))
    y = np.empty((N, len(pairs)))
    with np.errstate(divide="ignore", invalid="ignore"):
        for m, (j, k, i, l) in enumerate(pairs):
            B[m, l] += 1.0
            B[m, i] -= 1.0
            ratio = P_hat[:, j] / P_hat[:, k]
            y[:, m] = np.where(ratio > 0, np.log(np.abs(ratio)), np.nan) + math.log(A_hat[l] / A_hat[i])
    valid = np.isfinite(y)
    if valid.all():  # the usual case: one pattern, no sort
        patterns, groups = valid[:1], [slice(None)]
    else:
        # rows grouped by their pattern of valid pairs, each pattern packed into bytes
        codes = np.packbits(valid, axis=1)
        key = codes.view(np.dtype((np.void, codes.shape[1]))).reshape(-1)
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        patterns = valid[first]
        groups = [np.asarray(inverse).reshape(-1) == u for u in range(first.size)]
    for mask, rows in zip(patterns, groups):
        if not mask.any():
            continue
        Bv = B[mask][:, 1:]
        pinv = np.linalg.pinv(Bv)
        known = np.isclose(np.diag(pinv @ Bv), 1.0, atol=1e-9)
        x = y[rows][:, mask] @ pinv.T
        est = np.exp(x)
        est[:, ~known] = np.nan
        out[rows, 1:] = est
    return out[0] if single else out


def input_scaling_estimate(P_hat: np.ndarray, model: RobotModel, A_hat, nominal) -> np.ndarray:
    """Estimates of each a_i given a nominal P: a_i = ahat_i / c_i, c_i = <P_i, P_hat_i>/<P_i, P_i>.

    Returns NaN for a joint whose c_i is not positive.
    """
    P_hat = np.atleast_2d(np.asarray(P_hat, float))
    nominal = np.asarray(nominal, float)
    A_hat = np.broadcast_to(np.asarray(A_hat, float), (model.dof,))
    out = np.full((P_hat.shape[0], model.dof), np.nan)
    for i, blk in enumerate(model.blocks):
        pn = nominal[blk]
        denom = float(pn @ pn)
        if denom == 0:
            continue
        c = P_hat[:, blk] @ pn / denom
        with np.errstate(divide="ignore"):
            out[:, i] = np.where(c > 0, A_hat[i] / np.where(c > 0, c, 1.0), np.nan)
    return out


def _config(result) -> dict:
    cfg = dict(DEFAULTS)
    if result.scenario and isinstance(result.scenario.get("drift_monitor"), dict):
        cfg.update(result.scenario["drift_monitor"])
    return cfg


def _flags(result, cfg) -> np.ndarray | None:
    tol = cfg.get("tolerance")
    if tol is None or "drift_ratio" not in result.extra:
        return None
    A_hat = np.asarray(result.input_scaling_estimate, float)
    expected = np.asarray(cfg.get("expected_ratio") or (A_hat / A_hat[0]), float)
    with np.errstate(invalid="ignore"):
        flag = np.abs(result.extra["drift_ratio"] / expected - 1.0) > tol
        if "drift_input_scaling" in result.extra:
            flag |= np.abs(result.extra["drift_input_scaling"] / A_hat - 1.0) > tol
    return flag


def attach_drift_monitor(result, model: RobotModel, config: dict | None = None):
    """Return ``result`` with the drift monitor's time series in ``extra``.

    ``extra["drift_ratio"]`` (N, n): a_i / a_1 estimates; ``extra["drift_input_scaling"]``
    (N, n): a_i estimates (only with ``nominal_parameters``); ``extra["drift_flagged"]``
    (N, n): 1 where a joint is flagged (only with ``tolerance``). The result is unchanged when
    the monitor is disabled, the law does not adapt, or the model has no shared parameters.
    """
    cfg = dict(DEFAULTS)
    cfg.update(config or {})
    if not cfg["enabled"] or result.controller.get("law") != "adaptive" or not shared_pairs(model):
        return result
    A_hat = result.input_scaling_estimate
    extra = dict(result.extra)
    extra["drift_ratio"] = ratio_estimate(result.P_hat, model, A_hat)
    if cfg.get("nominal_parameters") is not None:
        extra["drift_input_scaling"] = input_scaling_estimate(
            result.P_hat, model, A_hat, cfg["nominal_parameters"]
        )
    out = dataclasses.replace(result, extra=extra)
    flags = _flags(out, cfg)
    if flags is not None:
        extra["drift_flagged"] = flags.astype(float)
        out = dataclasses.replace(result, extra=extra)
    return out


def drift_summary(result) -> dict[str, Any] | None:
    """The ``drift_monitor`` entry of metrics.json, or None when the result has no monitor.

    Keys: ``ratio_estimate`` (final a_i / a_1 per joint), ``expected_ratio``, ``true_ratio`` (of
    the simulated plant at the end), ``tolerance``, ``flagged`` (per joint, at the end),
    ``flagged_since`` (the time from which each flagged joint stayed flagged),
    ``input_scaling_estimate`` (final a_i, with a nominal P).
    """
    if "drift_ratio" not in result.extra:
        return None
    cfg = _config(result)
    A_hat = np.asarray(result.input_scaling_estimate, float)
    A_end = result.extra["input_scaling"][-1] if "input_scaling" in result.extra else result.input_scaling
    A_end = np.asarray(A_end, float)
    out: dict[str, Any] = {
        "ratio_estimate": result.extra["drift_ratio"][-1],
        "expected_ratio": cfg.get("expected_ratio") or (A_hat / A_hat[0]),
        "true_ratio": A_end / A_end[0],
        "tolerance": cfg.get("tolerance"),
        "flagged": None,
        "flagged_since": None,
        "input_scaling_estimate": (
            result.extra["drift_input_scaling"][-1] if "drift_input_scaling" in result.extra else None
        ),
    }
    if "drift_flagged" in result.extra:
        F = result.extra["drift_flagged"] > 0.5
        out["flagged"] = [bool(b) for b in F[-1]]
        since = []
        for i in range(F.shape[1]):
            if not F[-1, i]:
                since.append(None)
                continue
            clear = np.flatnonzero(~F[:, i])
            since.append(float(result.t[clear[-1] + 1]) if clear.size else float(result.t[0]))
        out["flagged_since"] = since
    return out


def plot_drift(result):
    """Figure of the drift monitor: estimated a_i / a_1 (and a_i with a nominal P) over time,
    with the true values of the simulated plant dashed. Returns a Matplotlib Figure."""
    from matplotlib.figure import Figure

    if "drift_ratio" not in result.extra:
        raise ValueError("result has no drift monitor (extra['drift_ratio'])")
    has_abs = "drift_input_scaling" in result.extra
    fig = Figure(figsize=(7.0, 5.5 if has_abs else 3.2), layout="constrained")
    axes = fig.subplots(2 if has_abs else 1, 1, sharex=True, squeeze=False)[:, 0]
    t = result.t
    A_t = result.extra.get("input_scaling")
    if A_t is None:
        A_t = np.broadcast_to(result.input_scaling, (t.size, result.dof))
    ax = axes[0]
    for i in range(1, result.dof):
        (line,) = ax.plot(t, result.extra["drift_ratio"][:, i], label=f"estimate a{i + 1}/a1")
        ax.plot(t, A_t[:, i] / A_t[:, 0], "--", color=line.get_color(), label=f"true a{i + 1}/a1")
    ax.set_ylabel("a_i / a_1")
    ax.set_title("Input-scaling drift monitor (Eq. 24)")
    ax.legend(loc="best", fontsize="small")
    if has_abs:
        ax = axes[1]
        for i in range(result.dof):
            (line,) = ax.plot(t, result.extra["drift_input_scaling"][:, i], label=f"estimate a{i + 1}")
            ax.plot(t, A_t[:, i], "--", color=line.get_color(), label=f"true a{i + 1}")
        ax.set_ylabel("a_i")
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return fig


__all__ = [
    "ratio_estimate", "input_scaling_estimate", "shared_pairs", "attach_drift_monitor",
    "drift_summary", "plot_drift",
]
