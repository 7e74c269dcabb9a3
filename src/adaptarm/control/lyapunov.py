"""V of Eq. (A1) along a run, from the law's weights and the kernel
:func:`adaptarm.control.kernels.lyapunov_value` (the compiled loop calls the same kernel)."""

from __future__ import annotations

import numpy as np

from ..models.base import RobotModel
from .kernels import is_diagonal_jit, lyapunov_value_jit


def lyapunov(model: RobotModel, controller, A, q, r, z, P_hat, P=None) -> np.ndarray:
    r"""V of Eq. (A1) along a run.

    .. math:: V = \tfrac12 r^T D r + \tfrac12 z^T A\hat A^{-1} K_i z
              + \tfrac12 \eta^T Q^{-1}\eta,\quad \eta = P - M(A\hat A^{-1})\hat P,\quad
              Q = M(A\hat A^{-1})\Gamma

    Parameters
    ----------
    model : RobotModel
        True robot (gives D(q)).
    controller : AdaptiveController
        Gives A_hat, Ki, Gamma; V is NaN for controllers without adaptation.
    A : array_like, shape (n,)
        True input scaling.
    q, r, z : ndarray, shape (N, n)
    P_hat : ndarray, shape (N, p)
    P : ndarray, optional
        True parameters (default ``model.parameters``).

    Returns
    -------
    V : ndarray, shape (N,)
        NaN throughout where V is not defined: no adaptation, or A A_hat^-1 K_i or
        M(A A_hat^-1) Gamma not symmetric (full gains outside Theorem 3.1 (i)).
    """
    N = q.shape[0]
    weights_of = getattr(controller, "lyapunov_weights", None)
    w = None if weights_of is None else weights_of(model, A)
    if w is None:
        return np.full(N, np.nan)
    LKi, ML, Q_inv = w
    P = np.ascontiguousarray(model.parameters if P is None else P, dtype=float)
    asc = np.ascontiguousarray
    q, r, z, P_hat = (asc(a, dtype=float) for a in (q, r, z, P_hat))
    eta = np.empty(P.size)
    diagonal = is_diagonal_jit(Q_inv)
    V = np.empty(N)
    for k in range(N):
        D = asc(model.mass_matrix(q[k]), dtype=float)
        V[k] = lyapunov_value_jit(D, r[k], z[k], P_hat[k], P, LKi, ML, Q_inv, diagonal, eta)
    return V
