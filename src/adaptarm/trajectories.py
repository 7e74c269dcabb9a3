"""Desired trajectories q_d(t): the paper's cubic (Eq. 27) and persistently exciting sines."""

from __future__ import annotations

import math

import numba
import numpy as np

from .signals import Reference
from .errors import ModelError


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
    """Sum of sines at time t into ``out`` (3, n), amplitudes A and angular frequencies W (n, k)."""
    for i in range(offset.size):
        q = offset[i]
        qd = 0.0
        qdd = 0.0
        for j in range(A.shape[1]):
            ph = W[i, j] * t
            s = math.sin(ph)
            c = math.cos(ph)
            q += A[i, j] * s
            qd += A[i, j] * W[i, j] * c
            qdd -= A[i, j] * W[i, j] * W[i, j] * s
        out[0, i] = q
        out[1, i] = qd
        out[2, i] = qdd


@numba.njit(cache=True)
def _cubic_grid(t, q0, dq, tf, out):  # pragma: no cover - compiled
    """Eq. (27) on a time grid into ``out`` (N, 3, n)."""
    for k in range(t.shape[0]):
        _cubic_kernel(t[k], q0, dq, tf, out[k])


@numba.njit(cache=True)
def _sines_grid(t, offset, A, W, out):  # pragma: no cover - compiled
    """The sum of sines on a time grid into ``out`` (N, 3, n)."""
    for k in range(t.shape[0]):
        _sines_kernel(t[k], offset, A, W, out[k])


class Cubic(Trajectory):
    """Cubic Hermite rest-to-rest move, Eq. (27), held at q_f after t_f.

    q_d(t) = q0 + (3 (t/tf)^2 - 2 (t/tf)^3)(qf - q0) for 0 <= t <= tf, then q_d = qf.
    """

    kind = "cubic"

    def __init__(self, q0, qf, tf: float):
        self.q0 = np.array(q0, dtype=float).reshape(-1)
        self.qf = np.array(qf, dtype=float).reshape(-1)
        if self.q0.shape != self.qf.shape:
            raise ModelError(f"trajectory q0 and qf lengths differ ({self.q0.size} and {self.qf.size})")
        if not (np.isfinite(tf) and tf > 0):
            raise ModelError(f"trajectory tf must be finite and positive, got {tf}")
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
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, 3, self.dof))
        _cubic_grid(np.ascontiguousarray(t), self.q0, self._dq, self.tf, out)
        return Reference(out[:, 0], out[:, 1], out[:, 2])


class Sines(Trajectory):
    """Sum of sines, persistently exciting for parameter convergence:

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
            raise ModelError(f"trajectory amplitude and frequency must have one list per joint ({n})")
        self.amplitude = [np.array(a, dtype=float).reshape(-1) for a in amplitude]
        self.frequency = [np.array(f, dtype=float).reshape(-1) for f in frequency]
        for i, (a, f) in enumerate(zip(self.amplitude, self.frequency)):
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
        for i, (a, f) in enumerate(zip(self.amplitude, self.frequency)):
            self._A[i, : a.size] = a
            self._W[i, : f.size] = 2 * np.pi * f

    def __call__(self, t: float) -> Reference:
        out = np.empty((3, self.dof))
        _sines_kernel(float(t), self.offset, self._A, self._W, out)
        return Reference(out[0], out[1], out[2])

    def sample(self, t) -> Reference:
        """q_d, q_d', q_d'' on a time grid."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, 3, self.dof))
        _sines_grid(np.ascontiguousarray(t), self.offset, self._A, self._W, out)
        return Reference(out[:, 0], out[:, 1], out[:, 2])
