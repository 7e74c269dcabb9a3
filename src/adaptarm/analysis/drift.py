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

Honest estimates: a copy says something about a_i only where the motion has excited its row
(:mod:`adaptarm.analysis.excitation`: the windowed information matrix of psi_i is well
conditioned). The monitor uses a pair of copies only from the time both their rows have been
excited (some window so far); a joint with no such pair gets no estimate: NaN in the time series,
``"not excited"`` in metrics.json, and it is never flagged. On the paper's single cubic, row 1 is
never excited (q_2 = 2 q_1 makes q_r1'' and q_r2'' proportional), so a_2 / a_1 is not reported.

A joint is flagged when its estimated ratio a_i / a_1 differs from the expected one (by default
the controller's belief ahat_i / ahat_1) by more than ``tolerance`` (relative); with a nominal
P, also when a_i differs from ahat_i by more than ``tolerance``.
"""

from __future__ import annotations

import math

import numpy as np

from .._frozen import frozen_buffer
from ..control.identification import NOT_EXCITED, excitation_settings  # noqa: F401  (re-exported)
from ..models.base import RobotModel
from .excitation import excitation

DEFAULTS = {
    "enabled": True,
    "tolerance": None,
    "expected_ratio": None,
    "nominal_parameters": None,
    "excitation_window": None,
    "excitation_threshold": None,
}


def _row_of(model: RobotModel, j: int) -> int:
    for i, blk in enumerate(model.blocks):
        if blk.start <= j < blk.stop:
            return i
    raise ValueError(f"parameter index {j} is in no block")


def shared_pairs(model: RobotModel) -> list[tuple[int, int, int, int]]:
    """(j, k, i, l): copy j in row i and copy k in row l (i != l) of one physical parameter
    (found once per model: its structure never changes)."""
    cached = model.__dict__.get("_shared_pairs")
    if cached is not None:
        return list(cached)
    pairs = []
    for group in model.shared_parameters:
        first = group[0]
        for other in group[1:]:
            i, l = _row_of(model, first), _row_of(model, other)
            if i != l:
                pairs.append((first, other, i, l))
    model.__dict__["_shared_pairs"] = tuple(pairs)
    return pairs


#: (N, n) -> :func:`_no_estimate`'s shared answer (read-only: one for every run of that size)
_NO_ESTIMATES: dict[tuple[int, int], np.ndarray] = {}


def _no_estimate(N: int, n: int, single: bool, shared: bool) -> np.ndarray:
    """The ratios where no pair of copies counts: 1 for joint 1, NaN for the others, at every
    sample (``shared``: read-only, one frozen row repeated without N copies of it)."""
    if shared and not single:
        got = _NO_ESTIMATES.get((N, n))
        if got is not None:
            return got
    row = np.full(n, np.nan)
    row[0] = 1.0
    if single:
        return row
    if shared:  # a view of immutable bytes: what frozen_array keeps as it is
        got = np.ndarray((N, n), dtype=float, buffer=row.tobytes(), strides=(0, 8))
        if len(_NO_ESTIMATES) < 64:
            _NO_ESTIMATES[(N, n)] = got
        return got
    return np.tile(row, (N, 1))


def ratio_estimate(P_hat: np.ndarray, model: RobotModel, A_hat, excited=None) -> np.ndarray:
    """Estimates of a_i / a_1 from the shared copies in P_hat, Eq. (24).

    Parameters
    ----------
    P_hat : ndarray, shape (N, p) or (p,)
    model : RobotModel
        Gives ``blocks`` and ``shared_parameters``.
    A_hat : array_like, shape (n,)
        The controller's fixed guess of A.
    excited : array_like of bool, shape (N, n) or (n,), optional
        Per sample and row, whether the row has been excited; a pair of copies counts only
        where both its rows have (default: every pair counts).

    Returns
    -------
    ndarray, shape (N, n) (or (n,))
        Column 0 is 1; NaN where a joint is not linked to joint 1 by copies with a positive ratio.
    """
    return _ratio_estimate(P_hat, model, A_hat, excited, shared=False)


def _ratio_estimate(
    P_hat, model: RobotModel, A_hat, excited, *, shared: bool, ever=None
) -> np.ndarray:
    """:func:`ratio_estimate`; with ``shared``, where no pair of copies counts anywhere, one
    read-only row repeated over the samples (what a Result keeps without a copy). ``ever``
    (n,) may say which rows ``excited`` has at some sample when it is a gate that only
    switches rows on (``excited_so_far``: its last row): then no pair counts anywhere unless
    both its rows are in ``ever``."""
    P_hat = np.asarray(P_hat, float)
    single = P_hat.ndim == 1
    P_hat = np.atleast_2d(P_hat)
    N, n = P_hat.shape[0], model.dof
    pairs = shared_pairs(model)
    if not pairs:
        return _no_estimate(N, n, single, shared)
    if excited is not None:
        G = np.asarray(excited, bool)
        if G.shape != (N, n):
            G = np.broadcast_to(G, (N, n))
        # no pair has both rows excited anywhere (each pair of rows asked once)
        row_pairs = model.__dict__.get("_shared_row_pairs")
        if row_pairs is None:
            row_pairs = frozenset((i, l) for _, _, i, l in pairs)
            model.__dict__["_shared_row_pairs"] = row_pairs
        if ever is not None:
            both = any(ever[i] and ever[l] for i, l in row_pairs)
        else:
            both = any((G[:, i] & G[:, l]).any() for i, l in row_pairs)
        if not both:
            return _no_estimate(N, n, single, shared)
    if shared:  # written here, then kept by the Result as it is (frozen_buffer)
        buf, ro = frozen_buffer(8 * N * n)
        out = np.frombuffer(buf, float).reshape(N, n)
        frozen = np.frombuffer(ro, float).reshape(N, n)
    else:
        out = frozen = np.empty((N, n))
    out.fill(np.nan)
    out[:, 0] = 1.0
    PT = np.ascontiguousarray(P_hat.T)  # each parameter's series contiguous
    A_hat = np.asarray(A_hat, float)
    if A_hat.shape != (n,):
        A_hat = np.broadcast_to(A_hat, (n,))
    B = np.zeros((len(pairs), n))
    # the log-ratios pair by pair, each pair's series contiguous (y (N, pairs) is a view)
    yT = np.empty((len(pairs), N))
    with np.errstate(divide="ignore", invalid="ignore"):
        for m, (j, k, i, l) in enumerate(pairs):
            B[m, l] += 1.0
            B[m, i] -= 1.0
            ratio = PT[j] / PT[k]
            ok = ratio > 0
            if excited is not None:  # a pair counts only where both its rows are excited
                ok &= G[:, i] & G[:, l]
            # log a_l/a_i = log(ratio) + log(ahat_l/ahat_i) where ok, NaN elsewhere
            row = yT[m]
            np.log(ratio, out=row)
            row += math.log(A_hat[l] / A_hat[i])
            row[~ok] = np.nan
    validT = np.isfinite(yT)
    if not validT.any():  # no pair usable anywhere (rows never excited)
        return out[0] if single else frozen
    y, valid = yT.T, validT.T
    # where a sample's pattern of valid pairs differs from the previous sample's
    step = validT[0, 1:] != validT[0, :-1]
    for m in range(1, len(pairs)):
        step |= validT[m, 1:] != validT[m, :-1]
    change = np.flatnonzero(step) + 1
    # each pattern of valid pairs (a row of ``valid``), and the samples that have it
    patterns: list[np.ndarray] | np.ndarray
    groups: list[slice | np.ndarray]
    if change.size < 64:
        # few runs of one pattern each (the excitation gate only switches pairs on): each run
        # a slice, each pattern's pseudo-inverse once
        bounds = np.concatenate(([0], change, [N]))
        patterns = [valid[a] for a in bounds[:-1]]
        groups = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    else:
        # rows grouped by their pattern of valid pairs, each pattern packed into bytes
        codes = np.packbits(valid, axis=1)
        key = codes.view(np.dtype((np.void, codes.shape[1]))).reshape(-1)
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        patterns = valid[first]
        groups = [np.asarray(inverse).reshape(-1) == u for u in range(first.size)]
    for mask, rows in zip(patterns, groups, strict=True):
        if not mask.any():
            continue
        pinv, known = _pair_solve(B, mask)
        x = y[rows][:, mask] @ pinv.T
        est = np.exp(x)
        est[:, ~known] = np.nan
        out[rows, 1:] = est
    return out[0] if single else frozen


_SOLVED: dict = {}


def _pair_solve(B: np.ndarray, mask: np.ndarray):
    """The least-squares solve of the log-ratios of the valid pairs ``mask`` of the incidence
    ``B``: (pinv of B's valid rows without joint 1's column, which joints it determines),
    remembered per (B, mask) (a few per robot)."""
    code = (B.shape, B.tobytes(), mask.tobytes())
    if code not in _SOLVED:
        Bv = B[mask][:, 1:]
        pinv = np.linalg.pinv(Bv)
        if len(_SOLVED) > 256:
            _SOLVED.clear()
        _SOLVED[code] = pinv, np.isclose(np.diag(pinv @ Bv), 1.0, atol=1e-9)
    return _SOLVED[code]


def input_scaling_estimate(
    P_hat: np.ndarray, model: RobotModel, A_hat, nominal, excited=None
) -> np.ndarray:
    """Estimates of each a_i given a nominal P: a_i = ahat_i / c_i, c_i = <P_i, P_hat_i>/<P_i, P_i>.

    Returns NaN for a joint whose c_i is not positive, or (with ``excited``, (N, n) or (n,)
    bool) whose row has not been excited.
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
    if excited is not None:
        out[~np.broadcast_to(np.asarray(excited, bool), out.shape)] = np.nan
    return out


def _flags(extra, cfg, A_hat) -> np.ndarray | None:
    tol = cfg.get("tolerance")
    if tol is None or "drift_ratio" not in extra:
        return None
    A_hat = np.asarray(A_hat, float)
    expected = np.asarray(cfg.get("expected_ratio") or (A_hat / A_hat[0]), float)
    with np.errstate(invalid="ignore"):
        flag = np.abs(extra["drift_ratio"] / expected - 1.0) > tol
        if "drift_input_scaling" in extra:
            flag |= np.abs(extra["drift_input_scaling"] / A_hat - 1.0) > tol
    return flag


def attach_drift_monitor(
    result,
    model: RobotModel,
    config: dict | None = None,
    excited=None,
    motion_key: str | None = None,
):
    """Return ``result`` with the drift monitor's time series in ``extra`` (one new Result).

    ``extra["drift_ratio"]`` (N, n): a_i / a_1 estimates, NaN where no pair of copies has both
    rows excited; ``extra["drift_input_scaling"]`` (N, n): a_i estimates (only with
    ``nominal_parameters``); ``extra["drift_flagged"]`` (N, n): 1 where a joint is flagged (only
    with ``tolerance``); ``extra["excitation"]`` (N, n): the measure of
    :func:`adaptarm.analysis.excitation.excitation` per row, ``extra["excited"]`` (N, n): 1
    where the window ending at t excites the row, ``extra["drift_excited"]``: 1 from the time
    the row has been excited. ``excited`` (N, n) bool may give the last of these instead (then
    the other two are not stored). The result is unchanged when the monitor is disabled, the law
    does not adapt, or the model has no shared parameters. ``motion_key`` names the run's
    desired motion for the excitation's cache (:func:`adaptarm.analysis.excitation.excitation`).
    """
    cfg = dict(DEFAULTS)
    cfg.update(config or {})
    if not monitor_applies(cfg, result.controller.get("law"), model):
        return result
    A_hat = result.input_scaling_estimate
    extra = dict(result.extra)
    if excited is None:
        exc = excitation(result, model, *excitation_settings(cfg), motion_key=motion_key)
        excited = exc.excited_so_far
        ever = excited[-1].tolist() if excited.shape[0] else None  # (a gate that only opens)
        extra["excitation"] = exc.measure
        extra["excited"], extra["drift_excited"] = exc.series
    else:
        excited = np.broadcast_to(np.asarray(excited, bool), result.q.shape)
        extra["drift_excited"] = excited.astype(float)
        ever = None
    extra["drift_ratio"] = _ratio_estimate(
        result.P_hat, model, A_hat, excited, shared=True, ever=ever
    )
    if cfg.get("nominal_parameters") is not None:
        extra["drift_input_scaling"] = input_scaling_estimate(
            result.P_hat, model, A_hat, cfg["nominal_parameters"], excited
        )
    flags = _flags(extra, cfg, A_hat)
    if flags is not None:
        extra["drift_flagged"] = flags.astype(float)
    return result.with_extra(extra)


def plot_drift(result):
    """Figure of the drift monitor: estimated a_i / a_1 (and a_i with a nominal P) over time,
    with the true values of the simulated plant dashed; a gap where the rows were not excited
    (a note for a joint never estimated); the run's events marked
    (:func:`adaptarm.style.mark_run`). Returns a Matplotlib Figure."""
    from .. import style as S

    if "drift_ratio" not in result.extra:
        raise ValueError("result has no drift monitor (extra['drift_ratio'])")
    has_abs = "drift_input_scaling" in result.extra
    with S.context():
        fig, axes = S.figure(
            2 if has_abs else 1,
            1,
            row_height=2.4,
            sharex=True,
            title="Input-scaling drift monitor (Eq. 24)",
        )
        axes = axes[:, 0]
        t = result.t
        A_t = result.extra.get("input_scaling")
        if A_t is None:
            A_t = np.broadcast_to(result.input_scaling, (t.size, result.dof))
        ax = axes[0]
        for i in range(1, result.dof):
            (line,) = S.plot(
                ax, t, result.extra["drift_ratio"][:, i], label=f"estimate a{i + 1}/a1"
            )
            S.plot(
                ax,
                t,
                A_t[:, i] / A_t[:, 0],
                "--",
                color=line.get_color(),
                label=f"true a{i + 1}/a1",
            )
        missing = [
            i
            for i in range(1, result.dof)
            if "drift_excited" in result.extra
            and not np.isfinite(result.extra["drift_ratio"][:, i]).any()
        ]
        if missing:  # no estimate at all: the motion never excited the rows it needs
            ax.text(
                0.02,
                0.95,
                ", ".join(f"a{i + 1}/a1" for i in missing) + ": not excited",
                transform=ax.transAxes,
                va="top",
                fontsize="small",
            )
        ax.set_ylabel("a_i / a_1 [1]")
        if has_abs:
            ax = axes[1]
            for i in range(result.dof):
                (line,) = S.plot(
                    ax, t, result.extra["drift_input_scaling"][:, i], label=f"estimate a{i + 1}"
                )
                S.plot(ax, t, A_t[:, i], "--", color=line.get_color(), label=f"true a{i + 1}")
            ax.set_ylabel("a_i [1]")
        S.mark_run(axes, result)
        for ax in axes:
            ax.legend(loc="best", fontsize="small")
        axes[-1].set_xlabel("t [s]")
        axes[-1].set_xlim(t[0], t[-1])
    return fig


__all__ = [
    "ratio_estimate",
    "input_scaling_estimate",
    "shared_pairs",
    "attach_drift_monitor",
    "plot_drift",
    "excitation_settings",
]


def monitor_applies(config: dict | None, law: str | None, model: RobotModel) -> bool:
    """Whether the drift monitor runs on a run of controller law ``law``
    (:func:`attach_drift_monitor` and :func:`final_drift_summary` ask it): it is enabled, the
    law is ``"adaptive"`` and the model has copies of a shared parameter in two rows."""
    cfg = dict(DEFAULTS)
    cfg.update(config or {})
    return bool(cfg["enabled"]) and law == "adaptive" and bool(shared_pairs(model))


__all__ += ["monitor_applies"]
