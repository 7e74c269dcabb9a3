"""Value checks every layer needs (one-line ModelErrors naming the value)."""

from __future__ import annotations

import numpy as np

from .errors import ModelError


def positive_vector(name: str, value, n: int) -> np.ndarray:
    """A length-n vector of finite positive numbers (a scalar is repeated)."""
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not np.isfinite(arr).all() or (arr <= 0).any():
        raise ModelError(f"{name} must be finite and positive, got {arr.tolist()}")
    return arr


def finite_vector(name: str, value, n: int) -> np.ndarray:
    """A length-n vector of finite numbers."""
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ModelError(f"{name} must have {n} entries, got {arr.size}")
    if not np.isfinite(arr).all():
        raise ModelError(f"{name} must be finite, got {arr.tolist()}")
    return arr
