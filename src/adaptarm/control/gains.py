"""Validation of controller gains: one-line errors naming the offending gain."""

from __future__ import annotations

import math

import numpy as np

from .._checks import all_finite, diagonal_matrix, filled
from .._checks import finite_vector as finite_vector  # re-exported
from .._checks import positive_vector as positive_vector  # re-exported
from ..errors import ModelError


def gain_matrix(
    name: str, value, n: int, *, definite: bool, allow_scalar: bool = True
) -> np.ndarray:
    """Return ``value`` as a symmetric (n, n) matrix, checked.

    ``value`` may be a scalar (times identity), a length-n vector (diagonal) or an (n, n)
    matrix. ``definite=True`` asks positive definite, otherwise positive semidefinite.
    """
    arr = np.array(value, dtype=float)
    if not all_finite(arr):
        raise ModelError(f"{name} must be finite, got {arr.tolist()}")
    if arr.ndim == 0 and allow_scalar:
        arr = filled(n, float(arr))
    if arr.ndim == 1:
        if arr.shape != (n,):
            raise ModelError(f"{name} must have {n} diagonal entries or be {n}x{n}, got {arr.size}")
        mat = diagonal_matrix(arr)
    elif arr.ndim == 2:
        if arr.shape != (n, n):
            raise ModelError(f"{name} must be {n}x{n}, got {arr.shape[0]}x{arr.shape[1]}")
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12):
            raise ModelError(f"{name} must be symmetric")
        mat = 0.5 * (arr + arr.T)
    else:
        raise ModelError(f"{name} must be a scalar, a vector or a matrix")
    # a diagonal matrix's eigenvalues are its entries
    eig = arr if arr.ndim == 1 else np.linalg.eigvalsh(mat) if n else np.zeros(0)
    low = min(eig.tolist(), default=math.inf)  # (finite: checked above)
    if definite and low <= 0:
        raise ModelError(f"{name} must be positive definite, has eigenvalue {eig.min():.6g}")
    if not definite and low < 0 and low < -1e-12 * max(1.0, np.abs(eig).max(initial=0.0)):
        raise ModelError(f"{name} must be positive semidefinite, has eigenvalue {eig.min():.6g}")
    return mat
