"""Reading TOML tables with one-line errors: the table walker :class:`Section` and the value
checks (:func:`number`, :func:`vector`, :func:`matrix_or_vector`, :func:`choice`, ...).

A check is a function ``check(keypath, value)`` that returns the value in plain Python types or
raises :class:`~adaptarm.errors.ScenarioError` with a message that starts with ``keypath``.
:class:`Section` applies checks to the keys of one table, fills defaults and refuses unknown keys
(with a did-you-mean). The scenario schema (:mod:`adaptarm.scenario`), sweeps and suites are
built from these.
"""

from __future__ import annotations

import copy
import difflib
import functools
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .errors import ScenarioError
from .io import read_input, shown_path

#: marks a key without a default: :meth:`Section.take` refuses its absence
REQUIRED = object()


# ------------------------------------------------------------------------------ value checks
def _fmt(v) -> str:
    s = repr(v)
    s = s if len(s) <= 60 else s[:57] + "..."
    return " ".join(s.split())  # one line whatever the value's repr holds


@functools.lru_cache(maxsize=4096)
def keyname(k: str) -> str:
    """A key as written in a message: as is, or quoted where it holds spaces, control
    characters or dots (so a message stays one line and the key is unambiguous)."""
    if k and k.isprintable() and not any(c.isspace() or c in '."' for c in k):
        return k
    return repr(k)


#: deepest nesting a scenario value may have (a gain matrix is two deep)
MAX_DEPTH = 16
#: the types that :func:`plain` returns as they are
_SCALARS = frozenset({float, int, str, bool, type(None)})


def _copy_default(v):
    """A copy of a default value (a scalar as is, a list of scalars by one list copy)."""
    t = type(v)
    if t in _SCALARS:
        return v
    if t is list and all(type(x) in _SCALARS for x in v):
        return list(v)
    return copy.deepcopy(v)


def plain(v, path: str = "scenario", depth: int = 0):
    """``v`` in plain Python types: NumPy scalars become ``int``/``float``/``bool``, arrays
    become (nested) lists, mappings become dicts with string keys.

    Raises
    ------
    ScenarioError
        For a non-string key or a value nested deeper than :data:`MAX_DEPTH`.
    """
    if depth > MAX_DEPTH:
        raise ScenarioError(f"{path}: nested deeper than {MAX_DEPTH} levels")
    t = type(v)
    if t in _SCALARS:
        return v  # already plain (the common case: checked before the slower isinstance tests)
    if t is list:
        if depth < MAX_DEPTH:
            for x in v:
                if type(x) not in _SCALARS:
                    break
            else:  # a list of plain scalars (a vector)
                return list(v)
        return [plain(x, f"{path}[{i}]", depth + 1) for i, x in enumerate(v)]
    if t is not dict:
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
    if t is dict or isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if type(k) is not str:
                if isinstance(k, np.str_):
                    k = str(k)
                if not isinstance(k, str):
                    raise ScenarioError(f"{path}: keys must be strings, got {_fmt(k)}")
            if type(x) in _SCALARS:  # (most values: no path to name)
                out[k] = x
                continue
            out[k] = plain(
                x, f"{path}.{keyname(k)}" if path != "scenario" else keyname(k), depth + 1
            )
        return out
    if isinstance(v, (list, tuple)):
        return type(v)(plain(x, f"{path}[{i}]", depth + 1) for i, x in enumerate(v))
    return v


class Section:
    """Reads one table of a scenario, tracks the keys used, and rejects unknown ones."""

    def __init__(self, data: Any, path: str):
        if data is None:
            data = {}
        if type(data) is not dict and not isinstance(data, Mapping):
            raise ScenarioError(f"{path}: must be a table, got {_fmt(data)}")
        for k in data:
            if not isinstance(k, str):
                raise ScenarioError(f"{path}: keys must be strings, got {_fmt(k)}")
        self.data = dict(data)
        self.path = path
        self.out: dict[str, Any] = {}
        #: key -> where it applies, for keys that exist but not with this section's choices
        self.elsewhere: dict[str, str] = {}

    def key(self, name: str) -> str:
        """Dotted path of key ``name`` in this section."""
        return f"{self.path}.{keyname(name)}"

    def error(self, name: str, msg: str) -> ScenarioError:
        """A ScenarioError about key ``name``."""
        return ScenarioError(f"{self.key(name)}: {msg}")

    def has(self, name: str) -> bool:
        """Whether the key was given."""
        return name in self.data

    def raw(self, name: str, default=REQUIRED):
        """The unvalidated value of a key (or ``default``)."""
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            raise ScenarioError(f"{self.key(name)}: missing required key")
        return default

    def take(self, name: str, check: Callable[[str, Any], Any], default=REQUIRED):
        """Validate key ``name`` with ``check(keypath, value)`` and store it in the output."""
        if name not in self.data or (self.data[name] is None and default is None):
            # None (never written in TOML) stands for "default" so that a normalised
            # scenario validates again unchanged
            if default is REQUIRED:
                raise ScenarioError(f"{self.key(name)}: missing required key")
            self.out[name] = _copy_default(default)
            return self.out[name]
        self.out[name] = check(self.key(name), self.data[name])
        return self.out[name]

    def only(self, names, where: str) -> None:
        """Keys ``names`` apply only ``where`` (e.g. "with mode = 'sampled'"): refuse any of
        them that is given (None, a normalised "not set", is dropped)."""
        for name in names:
            self.elsewhere[name] = where
            if name in self.data:
                if self.data[name] is not None:
                    raise self.error(name, f"only {where}")
                del self.data[name]

    def finish(self) -> dict[str, Any]:
        """The validated section; rejects unknown keys (with a did-you-mean)."""
        unknown = [k for k in self.data if k not in self.out]
        if unknown:
            k = unknown[0]
            if k in self.elsewhere:
                raise self.error(k, f"only {self.elsewhere[k]}")
            hint = difflib.get_close_matches(k, list(self.out), n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ScenarioError(f"{self.key(k)}: unknown key{extra}")
        return self.out


def _fine_float(v, positive: bool, nonneg: bool) -> bool:
    """Whether float ``v`` passes :func:`number` as it is (the common case, tested first)."""
    return (
        type(v) is float and math.isfinite(v) and (not positive or v > 0) and (not nonneg or v >= 0)
    )


def number(*, positive=False, nonneg=False, integer=False) -> Callable:
    """Check: a finite number (optionally positive, non-negative or whole)."""

    def check(path, v):
        if not integer and _fine_float(v, positive, nonneg):
            return v
        v = plain(v, path)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{path}: must be a number, got {_fmt(v)}")
        if isinstance(v, int) and abs(v) > 1e300:
            digits = int(abs(v).bit_length() * math.log10(2)) + 1
            raise ScenarioError(f"{path}: must be finite, got an integer of about {digits} digits")
        if not math.isfinite(v):
            raise ScenarioError(f"{path}: must be finite, got {v}")
        if integer and int(v) != v:
            raise ScenarioError(f"{path}: must be a whole number, got {v}")
        if positive and v <= 0:
            raise ScenarioError(f"{path}: must be positive, got {v}")
        if nonneg and v < 0:
            raise ScenarioError(f"{path}: must not be negative, got {v}")
        return int(v) if integer else float(v)

    return check


def choice(*options: str) -> Callable:
    """Check: one of the given strings."""

    def check(path, v):
        v = plain(v, path)
        if not isinstance(v, str) or v not in options:
            opts = ", ".join(repr(o) for o in options)
            hint = difflib.get_close_matches(str(v), options, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ScenarioError(f"{path}: must be one of {opts}, got {_fmt(v)}{extra}")
        return v

    return check


def string(path, v):
    """Check: a non-empty string."""
    v = plain(v, path)
    if not isinstance(v, str) or not v:
        raise ScenarioError(f"{path}: must be a non-empty string, got {_fmt(v)}")
    return v


def boolean(path, v):
    """Check: true or false."""
    v = plain(v, path)
    if not isinstance(v, bool):
        raise ScenarioError(f"{path}: must be true or false, got {_fmt(v)}")
    return v


def vector(n: int | None = None, *, positive=False, nonneg=False, min_len=1) -> Callable:
    """A list of finite numbers (length n where given)."""

    num = number(positive=positive, nonneg=nonneg)

    def check(path, v):
        v = plain(v, path)
        if type(v) is not list and (
            isinstance(v, (str, bytes, Mapping)) or not hasattr(v, "__len__")
        ):
            raise ScenarioError(f"{path}: must be a list of numbers, got {_fmt(v)}")
        vals = [
            x if _fine_float(x, positive, nonneg) else num(f"{path}[{i}]", x)
            for i, x in enumerate(v)
        ]
        if n is not None and len(vals) != n:
            raise ScenarioError(f"{path}: must have {n} entries, got {len(vals)}")
        if len(vals) < min_len:
            raise ScenarioError(f"{path}: must have at least {min_len} entries")
        return vals

    return check


def matrix_or_vector(n: int, *, allow_scalar=True) -> Callable:
    """A scalar, a length-n list (diagonal) or an n x n nested list, all finite."""

    def check(path, v):
        v = plain(v, path)
        if allow_scalar and not isinstance(v, (list, tuple)):
            return number()(path, v)
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
            rows = [vector(n)(f"{path}[{i}]", row) for i, row in enumerate(v)]
            if len(rows) != n:
                raise ScenarioError(f"{path}: must be {n}x{n}, got {len(rows)} rows")
            return rows
        return vector(n)(path, v)

    return check


def nested_lists(n: int) -> Callable:
    """One list of numbers per joint (n lists)."""

    def check(path, v):
        v = plain(v, path)
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise ScenarioError(f"{path}: must be a list of {n} lists (one per joint)")
        return [vector(None, min_len=0)(f"{path}[{i}]", row) for i, row in enumerate(v)]

    return check


def table(path, v):
    """Check: a TOML table."""
    v = plain(v, path)
    if not isinstance(v, Mapping):
        raise ScenarioError(f"{path}: must be a table, got {_fmt(v)}")
    return dict(v)


def string_list(path, v):
    """A list of non-empty strings."""
    v = plain(v, path)
    if isinstance(v, str) or not isinstance(v, (list, tuple)):
        raise ScenarioError(f"{path}: must be a list of strings, got {_fmt(v)}")
    return [string(f"{path}[{i}]", x) for i, x in enumerate(v)]


#: largest TOML file (scenario, sweep, suite) read, bytes
TOML_LIMIT = 4 * 2**20


def read_toml(path: str | os.PathLike, what: str = "TOML file") -> dict[str, Any]:
    """Read a TOML file (scenario, sweep, suite); anything wrong with it is a ScenarioError.

    Parameters
    ----------
    path : path
        A regular file of at most ``TOML_LIMIT`` bytes (:func:`adaptarm.io.read_input`).
    what : str, default "TOML file"
        What the file is, for the messages ("scenario file", "sweep file").

    Raises
    ------
    ScenarioError
        One line naming the file: missing, not a regular file, too large, unreadable, not
        UTF-8 or not valid TOML.
    """
    data = read_input(path, what=what, limit=TOML_LIMIT, error=ScenarioError)
    shown = shown_path(path)
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{what} {shown} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{what} {shown} is not valid TOML: {exc}") from None
