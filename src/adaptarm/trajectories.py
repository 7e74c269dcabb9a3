"""Desired trajectories q_d(t): the paper's cubic (Eq. 27), a sequence of such cubic moves
through waypoints, and persistently exciting sines."""

from __future__ import annotations

import numba
import numpy as np

from ._libm import sincos
from .errors import ModelError
from .signals import Reference

#: shortest move (Cubic's tf, a waypoint's duration), s: q_d'' of a move of T seconds scales as
#: 1/T^2, which for a T near the smallest float is no longer a number
MIN_DURATION = 1e-6


class Trajectory:
    """A desired joint trajectory with two continuous derivatives almost everywhere.

    Attributes
    ----------
    dof : int
    breakpoints : tuple of float
        Times where q_d'' is not smooth; integrators split there.
    """

    dof: int
    breakpoints: tuple[float, ...] = ()

    def __call__(self, t: float) -> Reference:
        """(q_d, q_d', q_d'') at time t, each shape (n,)."""
        raise NotImplementedError

    def sample(self, t) -> Reference:
        """(q_d, q_d', q_d'') on a time grid, each shape (len(t), n)."""
        t = np.asarray(t, dtype=float)
        refs = [self(float(ti)) for ti in t]
        return Reference(*(np.array([getattr(r, f) for r in refs]) for f in Reference._fields))


@numba.njit(cache=True)
def _cubic_kernel(t, q0, dq, tf, out):  # pragma: no cover - compiled
    """Eq. (27) at time t into ``out`` (3, n): rows q_d, q_d', q_d''."""
    u = min(max(t / tf, 0.0), 1.0)
    s = 3.0 * u * u - 2.0 * u * u * u
    sd = (6.0 * u - 6.0 * u * u) / tf
    sdd = 0.0 if t >= tf else (6.0 - 12.0 * u) / (tf * tf)
    for i in range(q0.size):
        out[0, i] = q0[i] + s * dq[i]
        out[1, i] = sd * dq[i]
        out[2, i] = sdd * dq[i]


@numba.njit(cache=True)
def _sines_kernel(t, offset, A, W, out):  # pragma: no cover - compiled
    """Sum of sines at time t into ``out`` (3, n), amplitudes A and angular frequencies W (n, k)
    (the sine and cosine of each phase from one :func:`adaptarm._libm.sincos`)."""
    for i in range(offset.size):
        q = offset[i]
        qd = 0.0
        qdd = 0.0
        for j in range(A.shape[1]):
            s, c = sincos(W[i, j] * t)
            q += A[i, j] * s
            qd += A[i, j] * W[i, j] * c
            qdd -= A[i, j] * W[i, j] * W[i, j] * s
        out[0, i] = q
        out[1, i] = qd
        out[2, i] = qdd


# the grids allocate nothing: compiled without reference counting (each out[k] view would
# otherwise cost two atomic operations)
@numba.njit(cache=True, _nrt=False)
def _cubic_grid(t, q0, dq, tf, out):  # pragma: no cover - compiled
    """Eq. (27) on a time grid into ``out`` (3, N, n): q_d, q_d', q_d'' each contiguous."""
    for k in range(t.shape[0]):
        _cubic_kernel(t[k], q0, dq, tf, out[:, k])


@numba.njit(cache=True, _nrt=False)
def _sines_grid(t, offset, A, W, out):  # pragma: no cover - compiled
    """The sum of sines on a time grid into ``out`` (3, N, n)."""
    for k in range(t.shape[0]):
        _sines_kernel(t[k], offset, A, W, out[:, k])


def _on_grid(grid, t, dof: int, *args) -> Reference:
    """(q_d, q_d', q_d'') on the grid ``t`` by a compiled ``grid`` kernel: three contiguous
    (N, n) arrays of one (3, N, n) block."""
    t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1))
    out = np.empty((3, t.size, dof))
    grid(t, *args, out)
    return Reference(out[0], out[1], out[2])


#: how a trajectory is evaluated inside a compiled call (:func:`flat_trajectory`)
TRAJ_PYTHON, TRAJ_CUBIC, TRAJ_SINES, TRAJ_WAYPOINTS = 0, 1, 2, 3


class Cubic(Trajectory):
    """Cubic Hermite rest-to-rest move, Eq. (27), held at q_f after t_f.

    q_d(t) = q0 + (3 (t/tf)^2 - 2 (t/tf)^3)(qf - q0) for 0 <= t <= tf, then q_d = qf.
    """

    kind = "cubic"

    def __init__(self, q0, qf, tf: float):
        self.q0 = np.array(q0, dtype=float).reshape(-1)
        self.qf = np.array(qf, dtype=float).reshape(-1)
        if self.q0.shape != self.qf.shape:
            raise ModelError(
                f"trajectory q0 and qf lengths differ ({self.q0.size} and {self.qf.size})"
            )
        if not (np.isfinite(tf) and tf > 0):
            raise ModelError(f"trajectory tf must be finite and positive, got {tf}")
        if tf < MIN_DURATION:
            raise ModelError(f"trajectory tf must be at least {MIN_DURATION:g} s, got {tf}")
        self.tf = float(tf)
        self.dof = self.q0.size
        self.breakpoints = (self.tf,)
        self._dq = self.qf - self.q0

    def __call__(self, t: float) -> Reference:
        out = np.empty((3, self.dof))
        _cubic_kernel(float(t), self.q0, self._dq, self.tf, out)
        return Reference(out[0], out[1], out[2])

    def sample(self, t) -> Reference:
        """Eq. (27) on a time grid; q_d'' = 0 from t_f on (held at q_f)."""
        return _on_grid(_cubic_grid, t, self.dof, self.q0, self._dq, self.tf)


class Sines(Trajectory):
    """Sum of sines, persistently exciting for parameter convergence.

    q_d,i(t) = offset_i + sum_k amplitude_ik sin(2 pi frequency_ik t).

    Parameters
    ----------
    offset : array_like, shape (n,)
    amplitude, frequency : list of lists
        One list per joint with one value per harmonic (rad, Hz).
    """

    kind = "sines"

    def __init__(self, offset, amplitude, frequency):
        self.offset = np.array(offset, dtype=float).reshape(-1)
        n = self.offset.size
        if len(amplitude) != n or len(frequency) != n:
            raise ModelError(
                f"trajectory amplitude and frequency must have one list per joint ({n})"
            )
        self.amplitude = [np.array(a, dtype=float).reshape(-1) for a in amplitude]
        self.frequency = [np.array(f, dtype=float).reshape(-1) for f in frequency]
        for i, (a, f) in enumerate(zip(self.amplitude, self.frequency, strict=True)):
            if a.shape != f.shape:
                raise ModelError(
                    f"trajectory amplitude[{i}] and frequency[{i}] must have the same length"
                )
        self.dof = n
        self.breakpoints = ()
        # pad to a rectangular (n, k) array for vectorised evaluation
        k = max((a.size for a in self.amplitude), default=0)
        self._A = np.zeros((n, k))
        self._W = np.zeros((n, k))
        for i, (a, f) in enumerate(zip(self.amplitude, self.frequency, strict=True)):
            self._A[i, : a.size] = a
            self._W[i, : f.size] = 2 * np.pi * f

    def __call__(self, t: float) -> Reference:
        out = np.empty((3, self.dof))
        _sines_kernel(float(t), self.offset, self._A, self._W, out)
        return Reference(out[0], out[1], out[2])

    def sample(self, t) -> Reference:
        """q_d, q_d', q_d'' on a time grid."""
        return _on_grid(_sines_grid, t, self.dof, self.offset, self._A, self._W)


@numba.njit(cache=True)
def _waypoints_kernel(t, Q, starts, ends, durations, out):  # pragma: no cover - compiled
    """Cubic moves of Eq. (27) through the rows of Q (m + 1, n), move k from Q[k] to Q[k + 1]
    over [starts[k], ends[k]] (durations[k] long), at time t into ``out`` (3, n)."""
    m = starts.size
    k = -1
    for j in range(m):
        if t >= starts[j]:
            k = j
    n = Q.shape[1]
    if k < 0:  # before the first move: at q0
        for i in range(n):
            out[0, i] = Q[0, i]
            out[1, i] = 0.0
            out[2, i] = 0.0
        return
    T = durations[k]
    u = (t - starts[k]) / T
    if t >= ends[k] or u >= 1.0:  # resting at Q[k + 1] (a dwell, or held after the last move)
        for i in range(n):
            out[0, i] = Q[k + 1, i]
            out[1, i] = 0.0
            out[2, i] = 0.0
        return
    s = 3.0 * u * u - 2.0 * u * u * u
    sd = (6.0 * u - 6.0 * u * u) / T
    sdd = (6.0 - 12.0 * u) / (T * T)
    for i in range(n):
        dq = Q[k + 1, i] - Q[k, i]
        out[0, i] = Q[k, i] + s * dq
        out[1, i] = sd * dq
        out[2, i] = sdd * dq


@numba.njit(cache=True, _nrt=False)
def _waypoints_grid(t, Q, starts, ends, durations, out):  # pragma: no cover - compiled
    """The waypoint moves on a time grid into ``out`` (3, N, n)."""
    for k in range(t.shape[0]):
        _waypoints_kernel(t[k], Q, starts, ends, durations, out[:, k])


class Waypoints(Trajectory):
    """A sequence of rest-to-rest cubic moves of Eq. (27) through waypoints, held at the last.

    Move k goes from q_k to q_{k+1} (q_0 = ``q0``, then the rows of ``points``) over
    ``durations[k]`` seconds, q_d(t) = q_k + (3 s^2 - 2 s^3)(q_{k+1} - q_k),
    s = (t - t_k) / T_k, with zero velocity at both ends; the arm then rests ``dwell`` seconds
    at q_{k+1} before the next move starts, and is held at the last point after the last move.

    Parameters
    ----------
    q0 : array_like, shape (n,)
    points : array_like, shape (m, n)
        The waypoints, one joint vector per move.
    durations : array_like, shape (m,)
        T_k of each move, s, at least ``MIN_DURATION``.
    dwell : float
        Rest at each waypoint, s, not negative.
    """

    kind = "waypoints"

    def __init__(self, q0, points, durations, dwell: float = 0.0):
        self.q0 = np.array(q0, dtype=float).reshape(-1)
        n = self.q0.size
        pts = np.array(points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 1 or pts.shape[1] != n:
            raise ModelError(
                f"trajectory points must be a list of joint vectors of {n} entries each"
            )
        self.points = pts
        self.durations = np.array(durations, dtype=float).reshape(-1)
        if self.durations.size != pts.shape[0]:
            raise ModelError(
                f"trajectory durations must have one entry per point ({pts.shape[0]}), "
                f"got {self.durations.size}"
            )
        if not np.all(np.isfinite(self.durations) & (self.durations > 0)):
            raise ModelError(
                f"trajectory durations must be finite and positive, got {self.durations.tolist()}"
            )
        if np.any(self.durations < MIN_DURATION):
            raise ModelError(
                f"trajectory durations must be at least {MIN_DURATION:g} s, got "
                f"{self.durations.tolist()}"
            )
        if not (np.isfinite(dwell) and dwell >= 0):
            raise ModelError(f"trajectory dwell must be finite and not negative, got {dwell}")
        self.dwell = float(dwell)
        self.dof = n
        self._Q = np.ascontiguousarray(np.vstack([self.q0, pts]))
        starts = np.zeros(self.durations.size)
        for k in range(1, starts.size):
            starts[k] = starts[k - 1] + self.durations[k - 1] + self.dwell
        self.starts = starts
        self.ends = starts + self.durations
        ends = self.ends
        # every move's start and end (a dwell ends where the next move starts)
        self.breakpoints = tuple(sorted({float(b) for b in (*self.starts, *ends) if b > 0}))

    def __call__(self, t: float) -> Reference:
        out = np.empty((3, self.dof))
        _waypoints_kernel(float(t), self._Q, self.starts, self.ends, self.durations, out)
        return Reference(out[0], out[1], out[2])

    def sample(self, t) -> Reference:
        """The moves on a time grid; q_d' = q_d'' = 0 while resting."""
        return _on_grid(
            _waypoints_grid, t, self.dof, self._Q, self.starts, self.ends, self.durations
        )


def flat_trajectory(traj) -> tuple:
    """The trajectory as ``(code, s, v0, v1, v2, A, W)`` for :func:`reference_flat`, so a
    compiled caller (the real-time step) evaluates it without a Python call: Cubic
    (tf, q0, q_f - q0), Sines (offset; amplitudes and angular frequencies (n, k)), Waypoints
    (starts, ends, durations; the points (m + 1, n)). Only these exact classes (a subclass may
    override ``__call__``); any other gives code ``TRAJ_PYTHON``. The arrays are copies: later
    edits of the object's attributes are not seen."""
    e1, e2 = np.zeros(0), np.zeros((0, 0))

    def c(a, dtype):  # a writable contiguous copy: one compiled signature for every object
        return np.array(a, dtype=dtype, order="C")

    if type(traj) is Cubic:
        return TRAJ_CUBIC, float(traj.tf), c(traj.q0, float), c(traj._dq, float), e1, e2, e2
    if type(traj) is Sines:
        return TRAJ_SINES, 0.0, c(traj.offset, float), e1, e1, c(traj._A, float), c(traj._W, float)
    if type(traj) is Waypoints:
        return (
            TRAJ_WAYPOINTS,
            0.0,
            c(traj.starts, float),
            c(traj.ends, float),
            c(traj.durations, float),
            c(traj._Q, float),
            e2,
        )
    return TRAJ_PYTHON, 0.0, e1, e1, e1, e2, e2


def flat_start(flat: tuple) -> np.ndarray:
    """q_d(0) of a :func:`flat_trajectory` (not ``TRAJ_PYTHON``): its kernel's own Python
    function at t = 0 (given the arguments :func:`reference_flat` gives it), the same
    arithmetic as the compiled kernel, so that nothing compiles.

    A first compiled run finds its initial q with it before its loop compiles: the kernel is
    then compiled by the second process beside the loop's first passes
    (:mod:`adaptarm.jit.prewarm`), and the loop loads it from the cache."""
    code, s, v0, v1, v2, A, W = flat
    n = A.shape[1] if code == TRAJ_WAYPOINTS else v0.shape[0]
    out = np.empty((3, n))
    if code == TRAJ_CUBIC:
        _cubic_kernel.py_func(0.0, v0, v1, s, out)
    elif code == TRAJ_SINES:
        _sines_kernel.py_func(0.0, v0, A, W, out)
    elif code == TRAJ_WAYPOINTS:
        _waypoints_kernel.py_func(0.0, A, v0, v1, v2, out)
    else:
        raise ValueError("flat_start: a trajectory the compiled loop evaluates from Python")
    return out[0]


def compile_kernels(out) -> None:
    """Compile the three trajectory kernels for the argument types :func:`reference_flat`
    gives them (a :func:`flat_trajectory`'s arrays, ``out`` the caller's (3, n) array), without
    running them: what a compiled loop's compile reaches (run beside it by
    :mod:`adaptarm.jit.prewarm`)."""
    f, v, m = numba.typeof(0.0), numba.typeof(np.zeros(1)), numba.typeof(np.zeros((1, 1)))
    o = numba.typeof(out)
    _cubic_kernel.compile((f, v, v, f, o))
    _sines_kernel.compile((f, v, m, m, o))
    _waypoints_kernel.compile((f, m, v, v, v, o))


@numba.njit(cache=True, inline="always")
def reference_flat(code, s, v0, v1, v2, A, W, t, out):  # pragma: no cover - compiled
    """The reference of a :func:`flat_trajectory` at time t into ``out`` (3, n), by the kernel
    of its class (:func:`_cubic_kernel`, :func:`_sines_kernel`, :func:`_waypoints_kernel`);
    ``TRAJ_PYTHON`` leaves ``out`` as the caller filled it."""
    if code == TRAJ_CUBIC:
        _cubic_kernel(t, v0, v1, s, out)
    elif code == TRAJ_SINES:
        _sines_kernel(t, v0, A, W, out)
    elif code == TRAJ_WAYPOINTS:
        _waypoints_kernel(t, A, v0, v1, v2, out)
