"""The Lyapunov function of the paper's proof, Eq. (A1) (:func:`lyapunov`, defined with the law in
:mod:`adaptarm.control.lyapunov`), and its dissipation, Eqs. (A2)-(A4)."""

from __future__ import annotations

import numpy as np

from ..control.lyapunov import lyapunov


def dissipation(controller, A, t, r) -> np.ndarray:
    r"""Cumulative integral of :math:`r^T A\hat A^{-1} K r`, which equals V(0) - V(t) (Eq. A4).

    Integrated by the trapezoidal rule on the output grid.
    """
    L = np.asarray(A, float) * controller.A_hat_inv
    LK = L[:, None] * controller.K
    w = np.einsum("ki,ij,kj->k", r, LK, r)
    import scipy.integrate  # on first use (its import is slow)

    return scipy.integrate.cumulative_trapezoid(w, t, initial=0.0)


__all__ = ["lyapunov", "dissipation"]
