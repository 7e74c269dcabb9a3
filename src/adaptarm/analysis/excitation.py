r"""Excitation of each row's parameters: can the motion identify p_i at all?

The adaptive law sees P only through Psi P (Eq. 5). Row i of the row-decoupled regressor
(Eq. 7) is psi_i^T, restricted to its own block p_i, so p_i is identifiable from a stretch of
motion only if the windowed information matrix of that row

.. math:: W_i(t) = \int_{t-T}^{t} \psi_i \psi_i^T \, dt

is non-singular. The measure (:func:`information_measure`) is the inverse condition number of
W_i normalised by its diagonal D_i = diag(W_i),

.. math:: \mu_i(t) = \lambda_{\min}(C_i) / \lambda_{\max}(C_i) \in [0, 1], \quad
          C_i = D_i^{-1/2} W_i D_i^{-1/2},

so it does not depend on the units of psi_i's columns (rescaling a column rescales a row and a
column of W_i, which D_i takes out): the plain lambda_min / lambda_max of W_i does, and on the
two-link arm a gravity column of order 10 beside acceleration columns of order 1 made it some
3e-4 on a motion that identifies every parameter. Dependence stays structural: a column that is
zero over the window, or columns dependent along the motion, give mu_i = 0 exactly (what rounding
leaves is cut off), so such a row is not excited at any threshold. The row counts as *excited*
over the window where mu_i reaches the threshold (default 1e-3). Over the first T seconds the
window is [0, t].

Calibration (paper's arm, T = 5 s, along the desired motion; the distance is
|P_hat_i - M(A_hat A^-1) P_i| of a 150 s sampled run at 1 kHz, K = 20, K_i = 0, Gamma = 5 I):

=======================================  ===================  ==========  ===================
motion                                   mu_1 (windows)       mu_2        distance row 1
=======================================  ===================  ==========  ===================
paper's cubic (examples/paper.toml)      0 (structural)       up to 0.36  3.43 -> 3.17, stays
the same, closed-loop Psi                up to 5.9e-4
waypoints (examples/waypoints.toml)      up to 0.16 (0 held)  up to 0.48  (finite motion)
1 sine per joint, 0.3 / 0.5 Hz           4e-4 .. 3e-3         >= 0.038    3.43 -> 0.02
2 sines, 0.3 + 0.7 / 0.5 + 1.1 Hz        >= 0.017             >= 0.099    3.43 -> 0.64
3 sines (+ 1.3 / 1.7 Hz)                 >= 0.030             >= 0.081    3.43 -> 0.70
4 sines (+ 1.9 / 2.3 Hz)                 >= 0.041             >= 0.086
=======================================  ===================  ==========  ===================

Sines are about q = [0.3, 0.8] rad with amplitudes 0.25 / f rad. On the Panda
(examples/panda.toml's robot, four 2 s waypoint moves) rows 1-4 give 0 (their columns, the
inertial parameters of every body beyond the joint, are dependent along this motion as along the
example's cubic), rows 5 and 6 at most 9e-11 and 6e-6, row 7 9e-3. The threshold 1e-3 lies above
everything a motion that cannot identify row i gives (0, and the cubic's closed-loop tracking
transient, 5.9e-4) and below the windows of every motion on which the estimate converges (a single
sine per joint, the weakest, sits at 3e-3 in most windows; several sines per joint stay above 1e-2
in every window). The measure says whether p_i is identifiable, not how fast it converges: that rate
is lambda_min of Gamma W_i, in units (``lambda_min``).

Which signals. By default psi_i is evaluated along the desired motion,
Psi(q_d, q_d', q_d', q_d''), i.e. Eqs. (1)-(3) with e = 0: the limit of the closed loop's
regressor as e -> 0, on which persistent excitation (and so the convergence of Eq. 24) is stated.
It depends only on the motion and the robot's structure, not on the gains or the run, so every
engine (the compiled batch included, which keeps no history of q) gives the same answer.
``signals="closed-loop"`` evaluates Psi(q, q', q_r', q_r'') with the controller's own error
signals (:meth:`adaptarm.control.base.Controller.signals`, Eqs. 1-3), i.e. what the adaptation
law of Eq. (23) actually saw; the tracking error then adds a little excitation of its own
(transient, decaying with e). On the paper's single cubic (Eq. 27) the columns q_r1'' and
q_r2'' of row 1 are proportional along the desired motion (q_2 = 2 q_1), so row 1 is never
excited: lambda_min about 1e-14 of lambda_max 183 over the run, mu_1 = 0.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .._frozen import frozen_array
from .._recent import Recent
from ..control.identification import EXCITATION_THRESHOLD, EXCITATION_WINDOW
from ..errors import AdaptarmError
from ..models.base import RobotModel
from ..models.kernels import kernels_for

#: default sliding window T, s
DEFAULT_WINDOW = EXCITATION_WINDOW
#: default threshold on the measure mu_i of W_i normalised by its diagonal (a condition number
#: below 1000; calibrated in the module's table)
DEFAULT_THRESHOLD = EXCITATION_THRESHOLD

SIGNALS = ("desired", "closed-loop")


@dataclass(frozen=True)
class Excitation:
    """Per-row excitation over a sliding window.

    Attributes
    ----------
    t : ndarray, shape (N,)
    measure : ndarray, shape (N, n)
        mu_i of W_i over [max(t0, t - window), t] (:func:`information_measure`: lambda_min /
        lambda_max of W_i normalised by its diagonal).
    lambda_min, lambda_max : ndarray, shape (N, n)
        The extreme eigenvalues of W_i (units of psi_i squared times s).
    excited : ndarray of bool, shape (N, n)
        measure >= threshold: the window ending at t excites row i.
    excited_so_far : ndarray of bool, shape (N, n)
        Some window ending at or before t excited row i (the estimate of p_i has had data that
        identify it).
    window, threshold : float
    signals : str
        "desired" or "closed-loop".
    """

    t: np.ndarray
    measure: np.ndarray
    lambda_min: np.ndarray
    lambda_max: np.ndarray
    excited: np.ndarray
    excited_so_far: np.ndarray
    window: float
    threshold: float
    signals: str = "desired"

    @cached_property
    def series(self) -> tuple[np.ndarray, np.ndarray]:
        """``excited`` and ``excited_so_far`` as float 0/1 arrays that cannot be made writable
        (what a Result's ``extra`` holds; made once per Excitation, so a remembered answer
        hands out the same two arrays to every run)."""
        return frozen_array(self.excited), frozen_array(self.excited_so_far)

    @property
    def excited_at_end(self) -> np.ndarray:
        """Per row: whether the last window excites it, shape (n,)."""
        return self.excited[-1].copy()

    @property
    def spans(self) -> list[list[tuple[float, float]]]:
        """Per row, the time spans [a, b] (s) over which the window ending at t excites it."""
        return [spans_of(self.t, self.excited[:, i]) for i in range(self.excited.shape[1])]

    def summary(self) -> dict:
        """JSON-ready: window, threshold, signals and per row excited (so far, at the end),
        the largest measure and the spans."""
        return {
            "window": self.window,
            "threshold": self.threshold,
            "signals": self.signals,
            "excited": [bool(b) for b in self.excited_so_far[-1]],
            "excited_at_end": [bool(b) for b in self.excited_at_end],
            "max_measure": [float(x) for x in self.measure.max(axis=0)],
            "spans": [[list(s) for s in row] for row in self.spans],
        }


def spans_of(t, flags) -> list[tuple[float, float]]:
    """The spans [t_a, t_b] of the grid ``t`` over which ``flags`` stays true."""
    x = np.concatenate(([0], np.asarray(flags, bool).astype(np.int8), [0]))
    d = np.diff(x)
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, stops, strict=True)]


def _check(window, threshold, signals) -> None:
    if type(window) is float and type(threshold) is float and signals in SIGNALS:
        if 0 < window < math.inf and 0 < threshold <= 1:  # (the common case; NaN fails)
            return
    if not (np.isfinite(window) and window > 0):
        raise AdaptarmError(f"excitation window must be finite and positive, got {window}")
    if not (np.isfinite(threshold) and 0 < threshold <= 1):
        raise AdaptarmError(f"excitation threshold must lie in (0, 1], got {threshold}")
    if signals not in SIGNALS:
        raise AdaptarmError(f"excitation signals must be one of {SIGNALS}, got {signals!r}")


def regressor_history(model: RobotModel, q, qd, qr_d, qr_dd) -> list[np.ndarray]:
    """The row regressors psi_i^T of Psi(q, q', q_r', q_r'') (Eqs. 5-7), each restricted to its
    block p_i, at every sample, through the model's own regressor: one array (N, m_i) per row."""
    N = np.shape(q)[0]
    rows = [np.empty((N, blk.stop - blk.start)) for blk in model.blocks]
    from ..models.kernels import kernels_for

    ks = kernels_for(model)
    if ks is not None:  # the model's compiled regressor over the series, in chunks
        from ..control.compiled import regressor_series
        from ..models.kernels import pack_geometry

        geom = pack_geometry(ks.geometry(model))
        for a, b, Psi in regressor_series(
            ks, geom, q, qd, qr_d, qr_dd, model.dof, model.n_parameters
        ):
            for i, blk in enumerate(model.blocks):
                rows[i][a:b] = Psi[:, i, blk]
        return rows
    buf = np.empty((model.dof, model.n_parameters))
    for k in range(N):
        model.regressor_into(q[k], qd[k], qr_d[k], qr_dd[k], buf)
        for i, blk in enumerate(model.blocks):
            rows[i][k] = buf[i, blk]
    return rows


#: memory (bytes) for the information matrices of one row; past it, W_i is evaluated on a
#: coarser grid (still integrated over every sample) and held between its points
MEMORY_BUDGET = 64e6


def _chunk(F, w, a: int, b: int) -> np.ndarray:
    """Trapezoidal integral of psi psi^T over the samples a..b (intervals a+1..b)."""
    wa = w[a:b]
    return (F[a:b].T * wa) @ F[a:b] + (F[a + 1 : b + 1].T * wa) @ F[a + 1 : b + 1]


def information_measure(W, noise=None) -> np.ndarray:
    r"""The excitation measure of information matrices: scale-free and structural.

    .. math:: \mu = \lambda_{\min}(C) / \lambda_{\max}(C), \quad
              C = D^{-1/2} W D^{-1/2}, \quad D = \operatorname{diag}(W),

    the inverse condition number of W normalised by its diagonal (C_jj = 1: the correlation
    matrix of the columns of psi_i). It does not change when a column of psi_i is rescaled
    (a gravity column of order 10 beside acceleration columns of order 1, or another unit), and
    it is 0 exactly, not a rounding residue, where the columns are dependent over the window:

    * a column whose window energy W_jj is not above its rounding ``noise`` (0 for a column
      identically zero over the window) makes the matrix singular: mu = 0, no division by zero;
    * lambda_min(C) within the rounding of C (the entries' relative rounding noise_j / W_jj,
      and the eigensolver's, a few eps lambda_max(C)) is 0: columns collinear along the motion
      give mu = 0, whatever the threshold.

    Parameters
    ----------
    W : ndarray, shape (..., m, m)
        Symmetric positive semi-definite information matrices.
    noise : ndarray, shape (..., m), optional
        The absolute rounding bound of each diagonal entry (a window of running sums: the number
        of terms summed times eps times the running sum's diagonal, :func:`windowed_measure`).
        Default: m eps diag(W), W's own rounding.

    Returns
    -------
    ndarray, shape (...)
        mu in [0, 1].
    """
    W = np.asarray(W, float)
    m = W.shape[-1]
    d = np.diagonal(W, axis1=-2, axis2=-1)
    eps = np.finfo(float).eps
    noise = m * eps * np.abs(d) if noise is None else np.asarray(noise, float)
    present = d > noise
    full = present.all(axis=-1)
    s = 1.0 / np.sqrt(np.where(present, d, 1.0))
    C = W * s[..., :, None]
    C *= s[..., None, :]
    ev = np.linalg.eigvalsh(C)  # its lower triangle
    hi = ev[..., -1]
    rel = np.where(present, noise / np.where(present, d, 1.0), 0.0)
    floor = rel.sum(axis=-1) + 8.0 * m * eps * hi
    lo = ev[..., 0]
    ok = full & (lo > floor) & (hi > 0)
    return np.where(ok, lo / np.where(ok, hi, 1.0), 0.0)


def windowed_measure(t, rows, window: float):
    """The measure (:func:`information_measure`) and the extreme eigenvalues of W_i(t) of every
    row on the grid ``t``.

    W_i is integrated by the trapezoidal rule over the samples in [max(t_0, t - window), t], as
    the difference of two running sums from t_0; the rounding of that difference (the number of
    terms times eps times the running sum) is the floor below which a column counts as zero
    over the window. Where the N matrices of a row would exceed :data:`MEMORY_BUDGET`, they are
    evaluated at every s-th sample only (s as small as the budget allows) and held until the
    next.

    Parameters
    ----------
    t : array_like, shape (N,)
    rows : list of ndarray, shape (N, m_i)
        psi_i^T of each row (:func:`regressor_history`).
    window : float

    Returns
    -------
    measure, lambda_min, lambda_max : ndarray, shape (N, n)
        mu_i of the diagonally normalised W_i (dimensionless, in [0, 1]) and the extreme
        eigenvalues of W_i itself (units of psi_i squared times s).
    """
    t = np.asarray(t, float)
    N, n = t.size, len(rows)
    mu = np.zeros((N, n))
    lmin = np.zeros((N, n))
    lmax = np.zeros((N, n))
    start = np.searchsorted(t, t - window * (1.0 + 1e-9), side="left")
    dt = np.diff(t)
    eps = np.finfo(float).eps
    for i, F in enumerate(rows):
        m = F.shape[1]
        if m == 0:
            continue
        if 2.0 * N * m * m * 8 <= MEMORY_BUDGET:
            O = F[:, :, None] * F[:, None, :]
            S = np.zeros_like(O)
            if N > 1:
                np.cumsum(0.5 * (O[1:] + O[:-1]) * dt[:, None, None], axis=0, out=S[1:])
            del O
            W = S - S[start]
            running = np.diagonal(S, axis1=1, axis2=2)
            terms = np.arange(N, dtype=float)
            E = None
        else:  # a coarser evaluation grid E; S only where W needs it
            stride = int(np.ceil(4.0 * N * m * m * 8 / MEMORY_BUDGET))
            E = np.unique(np.concatenate([np.arange(0, N, stride), [N - 1]]))
            U = np.unique(np.concatenate([E, start[E]]))
            SU = np.empty((U.size, m, m))
            acc = np.zeros((m, m))
            prev = 0
            w = 0.5 * dt
            for j, u in enumerate(U):
                if u > prev:
                    acc = acc + _chunk(F, w, prev, int(u))
                    prev = int(u)
                SU[j] = acc
            SE = SU[np.searchsorted(U, E)]
            W = SE - SU[np.searchsorted(U, start[E])]
            running = np.diagonal(SE, axis1=1, axis2=2)
            terms = E.astype(float)
        W = 0.5 * (W + np.swapaxes(W, 1, 2))
        ev = np.linalg.eigvalsh(W)
        hi = np.maximum(ev[:, -1], 0.0)
        lo = np.clip(ev[:, 0], 0.0, None)
        # each running sum's entries carry up to (terms + m) roundings of eps of it
        ratio = information_measure(W, (terms + m + 1.0)[:, None] * eps * running)
        if E is not None:  # held from each evaluation point to the next
            at = np.searchsorted(E, np.arange(N), side="right") - 1
            hi, lo, ratio = hi[at], lo[at], ratio[at]
        lmax[:, i] = hi
        lmin[:, i] = lo
        mu[:, i] = ratio
    return mu, lmin, lmax


def excitation_of(
    t,
    model: RobotModel,
    q,
    qd,
    qr_d,
    qr_dd,
    *,
    window: float = DEFAULT_WINDOW,
    threshold: float = DEFAULT_THRESHOLD,
    signals: str = "desired",
    motion_key: str | None = None,
) -> Excitation:
    """:class:`Excitation` of the regressor Psi(q, q', q_r', q_r'') sampled on the grid ``t``.

    For a model with compiled kernels the answer is remembered (its arrays read-only) for the
    last few inputs, keyed by the model's kernels and geometry and the exact bytes of the
    signals: a sweep over gains or faults along one desired motion computes it once.
    ``motion_key`` may stand for the bytes of the signals: a string naming the motion they are
    sampled from exactly (a trajectory's specification, from the caller that built the
    trajectory from it), the key then holding it and the shapes only, and a remembered answer
    is taken only where its grid equals ``t``."""
    _check(window, threshold, signals)
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (t, q, qd, qr_d, qr_dd)]
    key = _cache_key(model, arrays, window, threshold, signals, motion_key)
    hit = _CACHE.get(key) if key is not None else None
    if hit is not None and (motion_key is None or bool((hit.t == arrays[0]).all())):
        return hit
    t, q, qd, qr_d, qr_dd = arrays
    rows = regressor_history(model, q, qd, qr_d, qr_dd)
    mu, lmin, lmax = windowed_measure(t, rows, window)
    exc = mu >= threshold
    out = Excitation(
        t=np.array(t, float),
        measure=mu,
        lambda_min=lmin,
        lambda_max=lmax,
        excited=exc,
        excited_so_far=np.logical_or.accumulate(exc, axis=0),
        window=float(window),
        threshold=float(threshold),
        signals=signals,
    )
    if key is not None:  # remembered: every array frozen (a Result's extra keeps them uncopied)
        out = Excitation(
            t=frozen_array(out.t),
            measure=frozen_array(out.measure),
            lambda_min=frozen_array(out.lambda_min),
            lambda_max=frozen_array(out.lambda_max),
            excited=frozen_array(out.excited, bool),
            excited_so_far=frozen_array(out.excited_so_far, bool),
            window=out.window,
            threshold=out.threshold,
            signals=out.signals,
        )
        _CACHE.put(key, out)
    return out


#: how many answers of :func:`excitation_of` are remembered
CACHE_SIZE = 8
_CACHE = Recent(CACHE_SIZE)


def _cache_key(model: RobotModel, arrays, window, threshold, signals, motion_key=None):
    """The key of one call of :func:`excitation_of`, or None where the model's regressor is not
    fixed by its kernels and geometry (no compiled kernels)."""
    ks = kernels_for(model)
    if ks is None:
        return None
    geometry = model.__dict__.get("_geometry_key")  # (a model's geometry never changes)
    if geometry is None:
        geometry = model.__dict__["_geometry_key"] = ks.geometry_key(ks.geometry(model))
    digest: tuple[Any, ...] | bytes
    if motion_key is not None:  # the motion by name (its grid t is compared on a hit)
        digest = (geometry, motion_key, tuple(a.shape for a in arrays))
    else:  # the signals' bytes
        h = hashlib.sha1(geometry)  # the fastest of hashlib's digests here (hardware SHA)
        for k, a in enumerate(arrays):
            h.update(repr(a.shape).encode())
            same = next((j for j in range(k) if arrays[j] is a), None)
            if same is None:
                h.update(memoryview(a).cast("B"))
            else:  # the same array again (q_r' = q_d' along the desired motion): its index only
                h.update(f"={same}".encode())
        digest = h.digest()
    blocks = tuple((b.start, b.stop) for b in model.blocks)
    return (type(model), ks.module, blocks, digest, float(window), float(threshold), signals)


def reference_excitation(t, model: RobotModel, q_d, qd_d, qdd_d, **kwargs) -> Excitation:
    """Excitation along a desired motion: Psi(q_d, q_d', q_d', q_d''), Eqs. (1)-(3) at e = 0
    (``kwargs``: those of :func:`excitation_of`)."""
    return excitation_of(t, model, q_d, qd_d, qd_d, qdd_d, signals="desired", **kwargs)


def _reference_on(trajectory, t):
    if hasattr(trajectory, "sample"):
        return trajectory.sample(t)
    refs = [trajectory(float(tk)) for tk in t]
    return tuple(np.array([r[j] for r in refs]) for j in range(3))


def trajectory_excitation(
    trajectory,
    model: RobotModel,
    t_end: float,
    *,
    dt: float | None = None,
    t_start: float = 0.0,
    **kwargs,
) -> Excitation:
    """Excitation of a desired trajectory (a :class:`adaptarm.trajectories.Trajectory` or any
    callable t -> (q_d, q_d', q_d'')) on the grid k dt inside [t_start, t_end] (default dt:
    window / 500, at most 10 ms)."""
    window = kwargs.get("window", DEFAULT_WINDOW)
    _check(window, kwargs.get("threshold", DEFAULT_THRESHOLD), "desired")
    dt = min(window / 500.0, 0.01) if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise AdaptarmError(f"excitation grid step dt must be finite and positive, got {dt}")
    k0 = int(np.ceil(t_start / dt - 1e-9))
    k1 = max(int(np.floor(t_end / dt + 1e-9)), k0)
    t = np.arange(k0, k1 + 1) * dt
    ref = _reference_on(trajectory, t)
    return reference_excitation(t, model, ref[0], ref[1], ref[2], **kwargs)


class ExcitationTracker:
    """Whether each row has been excited so far along a desired trajectory, evaluated lazily
    (for a real-time controller): :meth:`update` evaluates the trajectory only in chunks of
    ``window / 10`` and stops once every row has been excited.

    The cost of an update is bounded by the window, not by t: it examines the windows ending
    since the previous update, but at most those ending in the last ``window`` before t (the
    grid from t - 2 window on). A first update at a large t (a Unix-time clock, a controller
    resumed late) or a long gap between updates therefore does not evaluate the trajectory
    back to 0 or over the whole gap."""

    def __init__(
        self,
        trajectory,
        model: RobotModel,
        *,
        window: float = DEFAULT_WINDOW,
        threshold: float = DEFAULT_THRESHOLD,
    ):
        _check(window, threshold, "desired")
        self.trajectory, self.model = trajectory, model
        self.window, self.threshold = float(window), float(threshold)
        self.dt = min(self.window / 500.0, 0.01)
        self.reset()

    def reset(self) -> None:
        """Back to t = 0, nothing excited."""
        self._t_done = 0.0
        self._started = False
        self._so_far = np.zeros(self.model.dof, dtype=bool)

    def update(self, t: float) -> np.ndarray:
        """Per row, whether some window ending at or before ``t`` excited it, shape (n,)."""
        if t < self._t_done - 1e-12:  # back in time (a reset): start again
            self.reset()
        if self._so_far.all():
            return self._so_far.copy()
        if self._started and t < self._t_done + self.window / 10.0:
            return self._so_far.copy()
        start = 0.0 if not self._started else max(0.0, self._t_done - self.window)
        first = self._t_done if self._started else -np.inf  # the first window end not yet seen
        if t - 2.0 * self.window > start:  # bounded: only the full windows ending in the last one
            start = t - 2.0 * self.window
            first = max(first, start + self.window)
        exc = trajectory_excitation(
            self.trajectory,
            self.model,
            t,
            dt=self.dt,
            t_start=start,
            window=self.window,
            threshold=self.threshold,
        )
        new = exc.t >= first
        if new.any():
            self._so_far |= exc.excited[new].any(axis=0)
        self._t_done = float(exc.t[-1])
        self._started = True
        return self._so_far.copy()


def excitation(
    result,
    model: RobotModel,
    window: float = DEFAULT_WINDOW,
    threshold: float = DEFAULT_THRESHOLD,
    *,
    signals: str = "desired",
    controller=None,
    motion_key: str | None = None,
) -> Excitation:
    """Per-row excitation of a run's regressor over a sliding window.

    Parameters
    ----------
    result : adaptarm.simulation.Result
    model : RobotModel
        The controller's model (its regressor and blocks).
    window : float
        T, s.
    threshold : float
        On the measure mu_i (:func:`information_measure`), in (0, 1].
    signals : {"desired", "closed-loop"}
        Psi along the desired motion (default), or with the run's own error signals of
        Eqs. (1)-(3), which needs ``controller`` (the law that made the run; its filter H(s)
        must be static, as the Result keeps no filter state).
    motion_key : str, optional
        With ``signals="desired"``: names the desired motion of ``result`` exactly (see
        :func:`excitation_of`; the runner passes its trajectory's specification).

    Returns
    -------
    Excitation
    """
    _check(window, threshold, signals)
    if signals == "desired":
        return reference_excitation(
            result.t,
            model,
            result.q_d,
            result.qd_d,
            result.qdd_d,
            window=window,
            threshold=threshold,
            motion_key=motion_key,
        )
    if controller is None or not hasattr(controller, "signals"):
        raise AdaptarmError("excitation with signals='closed-loop' needs the run's controller")
    if controller.filter.order:
        raise AdaptarmError(
            "excitation with signals='closed-loop' needs a static H(s) "
            "(the result does not record the filter state)"
        )
    from ..control.base import Reference

    N = result.t.size
    qr_d = np.empty((N, model.dof))
    qr_dd = np.empty((N, model.dof))
    x = controller.initial_state()
    for k in range(N):
        sig = controller.signals(
            result.q[k], result.qd[k], Reference(result.q_d[k], result.qd_d[k], result.qdd_d[k]), x
        )
        qr_d[k], qr_dd[k] = sig.qr_d, sig.qr_dd
    return excitation_of(
        result.t,
        model,
        result.q,
        result.qd,
        qr_d,
        qr_dd,
        window=window,
        threshold=threshold,
        signals="closed-loop",
    )


__all__ = [
    "Excitation",
    "ExcitationTracker",
    "excitation",
    "excitation_of",
    "reference_excitation",
    "trajectory_excitation",
    "windowed_measure",
    "information_measure",
    "regressor_history",
    "spans_of",
    "DEFAULT_WINDOW",
    "DEFAULT_THRESHOLD",
]
