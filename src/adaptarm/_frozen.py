"""Immutable values: read-only mappings, arrays that cannot be made writable again, and
:func:`freeze` / :func:`to_plain` between them.

What a run hands out (a :class:`adaptarm.simulation.Result`, a checkpoint, a validated
scenario, the excitation measure's arrays) is made of these, so no caller can change what
another shares. A bottom-layer module: every layer may freeze what it gives.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


class FrozenDict(dict):
    """A read-only dict: every method that would change it raises TypeError.

    A ``dict`` subclass, so ``isinstance(d, dict)``, ``json.dumps`` and ``dict(d)`` work as
    for a plain dict; ``dict(d)`` or ``d.copy()`` gives a mutable (shallow) copy.
    """

    __slots__ = ()

    def _read_only(self, *args, **kwargs):
        """Refused: raises TypeError (the mapping is read-only)."""
        raise TypeError("this mapping of a Result is read-only (dict(m) gives a mutable copy)")

    __setitem__ = __delitem__ = __ior__ = _read_only
    clear = pop = popitem = setdefault = update = _read_only

    def copy(self) -> dict:
        """A mutable shallow copy (a plain dict)."""
        return dict(self)

    def __reduce__(self):
        return (FrozenDict, (dict(self),))


def _is_frozen(a: np.ndarray) -> bool:
    """True if the memory at the end of the chain of bases is a bytes object or a read-only
    memoryview: then no array on the chain is writeable, and NumPy refuses
    ``setflags(write=True)`` on each (so their flags need not be read)."""
    b: object = a.base
    while isinstance(b, np.ndarray):
        b = b.base
    return type(b) is bytes or (type(b) is memoryview and b.readonly)


def frozen_buffer(nbytes: int) -> tuple[np.ndarray, memoryview]:
    """A writable buffer (uninitialised bytes) for an engine to fill, and the read-only view to
    hand out over it: ``np.frombuffer(view, ...)`` arrays cannot be made writable
    (:func:`frozen_array` keeps them without a copy); the engine drops the writable buffer once
    it has filled it."""
    buf = np.empty(nbytes, dtype=np.uint8)
    # numpy's stubs give ndarray its __buffer__ for Python >= 3.12 only (PEP 688)
    return buf, memoryview(buf).toreadonly()  # type: ignore[arg-type]


def frozen_array(a, dtype=float) -> np.ndarray:
    """``a`` as an array that cannot be made writable again: a view of an immutable bytes copy
    (one copy; none if ``a`` is already such an array of that dtype)."""
    if type(a) is not np.ndarray or (dtype is not None and a.dtype != dtype):
        a = np.asarray(a, dtype=dtype)
    if _is_frozen(a):
        return a
    out = np.frombuffer(a.tobytes(order="C"), dtype=a.dtype).reshape(a.shape)
    if not out.flags.aligned:  # not seen with CPython's allocator, but then keep speed
        own = np.array(a, order="C")
        own.setflags(write=False)
        out = own.view()
    return out


class _Frozen(FrozenDict):
    """A :class:`FrozenDict` made by :func:`freeze`: everything in it is frozen already."""

    __slots__ = ()


#: types ``freeze`` returns as they are, tested first (most of a scenario's leaves)
_SCALARS = frozenset((str, float, int, bool, type(None)))


def freeze(value):
    """A read-only copy of a plain value: mappings become :class:`FrozenDict`, lists and tuples
    tuples, arrays :func:`frozen_array` (dtype kept); other values are returned as they are.
    What ``freeze`` made is returned as it is (freezing again copies nothing)."""
    kind = type(value)
    if kind is _Frozen or kind in _SCALARS:
        return value
    if kind is dict:  # (scalar leaves, most of them, without a call each)
        return _Frozen({k: v if type(v) in _SCALARS else freeze(v) for k, v in value.items()})
    if kind is list or kind is tuple:
        return tuple(v if type(v) in _SCALARS else freeze(v) for v in value)
    if isinstance(value, Mapping):
        return _Frozen({k: freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    if isinstance(value, (set, frozenset)):
        return frozenset(freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        return frozen_array(value, dtype=None)
    return value


def to_plain(value):
    """A plain, mutable copy of a (frozen) value: dicts, lists, and writable arrays."""
    kind = type(value)
    if kind in _SCALARS:  # (most leaves, tested first)
        return value
    if kind is list:
        return [v if type(v) in _SCALARS else to_plain(v) for v in value]
    if kind is dict:
        return {k: v if type(v) in _SCALARS else to_plain(v) for k, v in value.items()}
    if isinstance(value, Mapping):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return np.array(value)
    return value


__all__ = ["FrozenDict", "frozen_buffer", "frozen_array", "freeze", "to_plain"]
