"""The Lyapunov function of the paper's proof, Eq. (A1), and its dissipation, Eqs. (A2)-(A4)."""

from __future__ import annotations

import numpy as np
import scipy.integrate

from ..models.base import RobotModel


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
    if not getattr(controller, "adapt", False) or not hasattr(controller, "Gamma"):
        return np.full(N, np.nan)
    P = model.parameters if P is None else np.asarray(P, float)
    L = np.asarray(A, float) * controller.A_hat_inv
    LKi = L[:, None] * controller.Ki
    ML = model.block_scaling(L)
    Q = ML[:, None] * controller.Gamma
    if not (np.allclose(LKi, LKi.T, rtol=1e-12, atol=1e-14) and np.allclose(Q, Q.T, rtol=1e-12, atol=1e-14)):
        # a full K_i or Gamma with this A: outside Theorem 3.1 (A1 is not a Lyapunov function)
        return np.full(N, np.nan)
    Q_inv = np.linalg.inv(Q)
    eta = P[None, :] - ML[None, :] * P_hat
    V = np.empty(N)
    for k in range(N):
        D = model.mass_matrix(q[k])
        V[k] = 0.5 * (r[k] @ D @ r[k] + z[k] @ LKi @ z[k] + eta[k] @ Q_inv @ eta[k])
    return V


def dissipation(controller, A, t, r) -> np.ndarray:
    r"""Cumulative integral of :math:`r^T A\hat A^{-1} K r`, which equals V(0) - V(t) (Eq. A4).

    Integrated by the trapezoidal rule on the output grid.
    """
    L = np.asarray(A, float) * controller.A_hat_inv
    LK = L[:, None] * controller.K
    w = np.einsum("ki,ij,kj->k", r, LK, r)
    return scipy.integrate.cumulative_trapezoid(w, t, initial=0.0)
