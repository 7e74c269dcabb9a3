"""Value checks every layer needs (one-line ModelErrors naming the value).

The checks run on every object a run builds, mostly on vectors of a few entries: for those, a
pass over the entries in Python costs less than NumPy's per-call overhead (:func:`all_finite`,
:func:`all_positive`), and larger arrays are checked by NumPy.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ModelError

#: up to this many entries an array is checked entry by entry in Python
_SMALL = 64


def all_finite(arr: np.ndarray) -> bool:
    """Whether every entry of ``arr`` is finite."""
    if arr.size <= _SMALL:
        return all(map(math.isfinite, arr.ravel().tolist()))
    return bool(np.isfinite(arr).all())


def all_positive(arr: np.ndarray) -> bool:
    """Whether every entry of ``arr`` is finite and > 0 (NaN is not)."""
    if arr.size <= _SMALL:
        return all(0.0 < x < math.inf for x in arr.ravel().tolist())
    return bool(np.isfinite(arr).all() and (arr > 0).all())


def filled(n: int, value: float) -> np.ndarray:
    """A length-n float vector of ``value`` (``np.full`` without its Python-level overhead)."""
    arr = np.empty(n)
    arr.fill(value)
    return arr


def diagonal_matrix(d: np.ndarray) -> np.ndarray:
    """The (n, n) matrix with diagonal ``d`` (``np.diag`` of a vector, without its overhead)."""
    n = d.shape[0]
    out = np.zeros((n, n))
    out.flat[:: n + 1] = d
    return out


def positive_vector(name: str, value, n: int) -> np.ndarray:
    """A length-n vector of finite positive numbers (a scalar is repeated)."""
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = filled(n, arr[0])
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not all_positive(arr):
        raise ModelError(f"{name} must be finite and positive, got {arr.tolist()}")
    return arr


def limit_vector(name: str, value, n: int) -> np.ndarray:
    """A length-n vector of per-entry limits (a scalar is repeated): positive numbers, inf
    for an entry without a limit; NaN, zero and negative numbers are refused."""
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = filled(n, arr[0])
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not all(x > 0.0 for x in arr.tolist()):  # also False for NaN
        raise ModelError(f"{name} must be positive (inf: no limit), got {arr.tolist()}")
    return arr


def finite_vector(name: str, value, n: int) -> np.ndarray:
    """A length-n vector of finite numbers."""
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not all_finite(arr):
        raise ModelError(f"{name} must be finite, got {arr.tolist()}")
    return arr
