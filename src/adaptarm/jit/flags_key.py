"""Numba's compile flags as a cache key at the cost of a dict comparison.

Numba types each call of an overloaded function (an operator on arrays, a NumPy function, an
``@overload`` of adaptarm's) through a cache keyed by, among others, the compile's flags
(``numba.core.compiler.Flags``, looked up in ``typing.templates``' ``_get_impl``): every such
call hashes the flags and compares them with those of the cached entries. Numba's
``TargetConfig.__hash__`` and ``__eq__`` build a dict of every option's value through its
property each time (some 50 options): about 60,000 hashes and comparisons in a first compile of
``real_robot.toml``'s loop, 0.36 s of it.

:func:`install` gives ``Flags`` a ``__hash__`` and an ``__eq__`` with the same answers, found
without the properties:

- the hash: Numba's is that of the sorted option *names*, the same for every ``Flags``; it is
  computed once;
- equality: two ``Flags`` with the same options set to the same values are equal; otherwise
  the values (set, or the option's default) of the options either one sets are compared, as
  Numba compares the values of all of them (the others are their defaults in both).

Other configuration classes, and a ``Flags`` compared with one of them, keep Numba's methods.
It applies only where Numba's methods are the ones it was written for (their sources below, and
every option of ``Flags`` read through the property Numba makes for it); with any other Numba
it does nothing. ``ADAPTARM_FLAGS_KEY=0`` turns it off.
"""

from __future__ import annotations

import inspect
from typing import Any

from ._once import installer

#: the lines of ``numba.core.targetconfig.TargetConfig`` whose answers this reproduces
_SOURCES = {
    "__hash__": "return hash(tuple(sorted(self.values())))",
    "__eq__": "return self.values() == other.values()",
    "values": "return {k: getattr(self, k) for k in self.options}",
}


def _install() -> bool:
    try:
        from numba.core import targetconfig
        from numba.core.compiler import Flags

        base = targetconfig.TargetConfig
        sources = {name: inspect.getsource(getattr(base, name)) for name in _SOURCES}
        options = dict(Flags.options)
    except (ImportError, AttributeError, OSError, TypeError):
        return False
    if not all(line in sources[name] for name, line in _SOURCES.items()):
        return False
    if Flags.__hash__ is not base.__hash__ or Flags.__eq__ is not base.__eq__:
        return False
    for name in options:  # each option read as Numba's property reads it
        prop = getattr(Flags, name, None)
        getter = getattr(prop, "fget", None)
        if not isinstance(prop, property) or "make_prop" not in getattr(getter, "__qualname__", ""):
            return False
    key = hash(tuple(sorted(options)))  # Numba's hash: sorted(values()) sorts the names
    defaults = {name: option.default for name, option in options.items()}
    numba_hash, numba_eq = base.__hash__, base.__eq__

    def flags_hash(self: Any) -> int:
        if type(self) is Flags:
            return key
        return numba_hash(self)

    def flags_eq(self: Any, other: Any) -> Any:
        if type(self) is not Flags or type(other) is not Flags:
            return numba_eq(self, other)
        mine, theirs = self._values, other._values
        if mine == theirs:
            return True
        # the options either one sets (the others are their defaults on both sides), compared
        # as the dicts of Numba's values() compare them
        for name in mine.keys() | theirs.keys():
            if name not in defaults:
                return numba_eq(self, other)
            default = defaults[name]
            a, b = mine.get(name, default), theirs.get(name, default)
            if not (a is b or a == b):
                return False
        return True

    flags_hash.__wrapped__ = numba_hash  # type: ignore[attr-defined]
    flags_eq.__wrapped__ = numba_eq  # type: ignore[attr-defined]
    Flags.__hash__ = flags_hash
    Flags.__eq__ = flags_eq
    return True


#: Put the faster flags key in place (once per process); True if it is in place.
#: ``ADAPTARM_FLAGS_KEY=0``: never.
install = installer("ADAPTARM_FLAGS_KEY", _install)
