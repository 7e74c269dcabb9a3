"""The compile flags' hash and comparison (adaptarm.jit.flags_key): Numba's answers, found
without reading every option through its property."""

from __future__ import annotations

import inspect
import itertools

import numba
import numpy as np
import pytest
from numba.core import targetconfig
from numba.core.compiler import Flags

from adaptarm.jit import flags_key


def test_installed_exactly_where_numba_has_the_methods_it_reproduces():
    base = targetconfig.TargetConfig
    expected = all(
        line in inspect.getsource(getattr(base, name)) for name, line in flags_key._SOURCES.items()
    )
    assert flags_key.install() is expected


def _flags_variety() -> list[Flags]:
    """Flags unset, set to their defaults, set otherwise, and copies of each."""
    out = [Flags()]
    names = [n for n, o in Flags.options.items() if o.type is bool][:6]
    for k in range(1, len(names) + 1):
        for chosen in itertools.combinations(names, k):
            f = Flags()
            for name in chosen:
                setattr(f, name, not Flags.options[name].default)
            out.append(f)
    for name in names[:3]:  # set explicitly to the default: equal to the unset flags
        f = Flags()
        setattr(f, name, Flags.options[name].default)
        out.append(f)
    f = Flags()
    f.error_model = "numpy"
    out.append(f)
    out += [Flags(copy_from=f) for f in out[:5]]
    return out


def test_the_same_hash_and_equality_as_numba_gives():
    if not flags_key.install():
        pytest.skip("this Numba's flags are not the ones the faster key was written for")
    numba_hash = Flags.__hash__.__wrapped__
    numba_eq = Flags.__eq__.__wrapped__
    flags = _flags_variety()
    assert len({tuple(sorted(f._values.items())) for f in flags}) > 20
    equal_pairs = 0
    for a in flags:
        assert hash(a) == numba_hash(a)
        for b in flags:
            assert (a == b) is numba_eq(a, b)
            assert (a != b) is (not numba_eq(a, b))
            equal_pairs += a == b
    assert equal_pairs > len(flags)  # some distinct objects are equal (defaults, copies)

    class Other(targetconfig.TargetConfig):
        opt = targetconfig.Option(type=bool, default=False, doc="another configuration")

    other = Other()
    assert (Flags() == other) is numba_eq(Flags(), other)
    assert hash(other) == numba_hash(other)


def test_an_overloaded_call_compiles_once_per_flags_and_computes_as_before():
    """The typing cache that keys on the flags still finds its entries: a function calling
    NumPy's overloads compiles and computes the same, and again for other flags."""

    def f(x):
        return np.sum(x * x) + np.max(np.abs(x))

    x = np.linspace(-2.0, 3.0, 11)
    expected = f(x)
    assert numba.njit(f)(x) == expected
    assert numba.njit(error_model="numpy")(f)(x) == expected
    assert numba.njit(fastmath=False, boundscheck=True)(f)(x) == expected
