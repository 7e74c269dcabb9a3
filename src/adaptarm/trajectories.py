"""Desired trajectories q_d(t): the paper's cubic (Eq. 27) and persistently exciting sines."""

from __future__ import annotations

import numpy as np

from .control.base import Reference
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
        return Reference(*(a[0] for a in self.sample(np.array([float(t)]))))

    def sample(self, t) -> Reference:
        """Eq. (27) on a time grid, vectorised; q_d'' = 0 from t_f on (held at q_f)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        u = np.clip(t / self.tf, 0.0, 1.0)[:, None]
        s = 3 * u**2 - 2 * u**3
        sd = (6 * u - 6 * u**2) / self.tf
        sdd = np.where(t[:, None] >= self.tf, 0.0, (6 - 12 * u) / self.tf**2)
        return Reference(self.q0 + s * self._dq, sd * self._dq, sdd * self._dq)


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
        return Reference(*(a[0] for a in self.sample(np.array([float(t)]))))

    def sample(self, t) -> Reference:
        """q_d, q_d', q_d'' on a time grid, vectorised over t."""
        t = np.asarray(t, dtype=float).reshape(-1)
        ph = self._W[None, :, :] * t[:, None, None]
        s, c = np.sin(ph), np.cos(ph)
        return Reference(
            self.offset + (self._A * s).sum(axis=2),
            (self._A * self._W * c).sum(axis=2),
            -(self._A * self._W**2 * s).sum(axis=2),
        )
