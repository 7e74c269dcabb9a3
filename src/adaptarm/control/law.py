r"""The Law interface: a control law declared once, run by every engine.

A law is a class that says, once, everything adaptarm needs to run it: its name, its
``[controller]`` keys with their checks and defaults (:class:`Key`), the parts of its state, the
point at which it evaluates the regressor Psi, and its output and state derivative as one plain
Python function that Numba compiles. From that declaration adaptarm derives the scenario schema
of the law (and its one-line errors), the state layout, the Result's entries, and the compiled
code of the sampled loop, the batch runner and the real-time step; the continuous and Python
sampled engines call the very same compiled function.

A user's law is a file::

    [controller]
    law = "my_laws.py:MyLaw"     # a path relative to the scenario (or suite) file
    # or law = "package.module:MyLaw", an importable module

and ``adaptarm.simulate`` and :class:`adaptarm.realtime.Controller` take the class itself.

The law's state is ``x = [z, P_hat, x_f, parts...]``: every law carries the integral of r,
``z`` (n), and the estimate ``P_hat`` (p) that results and figures report (a law that does not
integrate or adapt leaves their derivatives zero), the error filter's state ``x_f`` (m, handled
by adaptarm), then the law's own :attr:`Law.parts` in the order declared.

What the compiled function sees is split as Pinocchio splits ``Model`` from ``Data``:

- ``C``, the law's constants (read-only, made once when the law is built): every entry that
  :meth:`Law.constants` returns (by default each key's value, under the key's name), plus
  ``A_hat_inv`` (n), the diagonal of A_hat^-1 (Eq. 17);
- ``W``, the law's scratch (writable, :attr:`Law.scratch` entries, private to each run), and its
  state parts and their derivatives, which it writes.

The signals it may take are those of Eqs. (1)-(3): ``q, qd`` (measurement), ``q_d, qd_d,
qdd_d`` (reference), ``e, ed, r, qr_d, qr_dd``; and ``Psi``, the regressor at
:attr:`Law.regressor_at`. It names the arguments it wants; adaptarm passes them by name.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import inspect
import math
import os
import sys
import threading
from collections import namedtuple
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from ..errors import ModelError, ScenarioError
from ..fields import boolean, choice, matrix_or_vector, number, vector
from ..io import read_input
from ..models.base import RobotModel
from ..signals import Reference
from .base import Controller
from .filters import ErrorFilter
from .gains import finite_vector, gain_matrix

#: the largest law file read, bytes
LAW_FILE_LIMIT = 4 * 1024 * 1024
#: ``REQUIRED`` default of a :class:`Key`: the key must be given
REQUIRED = object()

#: the signals a law's function may take (Eqs. 1-3)
SIGNALS = ("q", "qd", "q_d", "qd_d", "qdd_d", "e", "ed", "r", "qr_d", "qr_dd")
#: what :attr:`Law.regressor_at` may name for Psi(q, u, v, w)'s u, v, w
POINTS = ("qd", "qd_d", "qdd_d", "qr_d", "qr_dd", "zeros")
#: the constants every law's ``C`` holds besides its own: H(s) of Eq. (2) (``c``, ``A_f``,
#: ``B_f``, ``C_f``), A_hat^-1, and the fields the sampled engines' update reads (``robust``,
#: ``lower``, ``upper``: no projection clip for a law of this interface; ``law``: -1), and
#: ``work``, the scratch
COMMON = ("law", "A_hat_inv", "c", "A_f", "B_f", "C_f", "robust", "lower", "upper", "work")
#: the keys of ``[controller]`` that every law takes, handled by adaptarm
COMMON_KEYS = (
    "law",
    "friction",
    "filter",
    "input_scaling_estimate",
    "initial_parameters",
    "initial_parameter_scale",
)
#: names a law may not give its own keys, constants or state parts
RESERVED = frozenset(
    COMMON
    + COMMON_KEYS
    + SIGNALS
    + ("z", "P_hat", "x_f", "Psi", "C", "W", "tau", "dz", "dP_hat", "dx_f", "t")
)


class LawError(ScenarioError):
    """A law file or class that cannot be used: one line naming the file and the problem."""


# ------------------------------------------------------------------------------------ keys
@dataclass(frozen=True)
class Key:
    """One ``[controller]`` key of a law: its kind, default, unit and description.

    Make keys with the constructors :meth:`number`, :meth:`gain`, :meth:`vector`,
    :meth:`boolean` and :meth:`choice`. The scenario schema checks a key with its kind (the
    same one-line errors as the built-in keys), and the law receives the converted value:
    a float, an int, a bool, a string, an (size,) vector or a symmetric (size, size) matrix.

    Attributes
    ----------
    kind : str
        ``"number"``, ``"integer"``, ``"gain"``, ``"vector"``, ``"boolean"`` or ``"choice"``.
    default : object
        The value when the key is omitted (:data:`REQUIRED`: it must be given).
    size : str or int or None
        ``"n"`` (joints), ``"p"`` (parameters) or a number: the size of a gain or vector.
    positive, nonneg, definite : bool
        Checks of numbers and vectors (``positive``, ``nonneg``) and gains (``definite``:
        positive definite, otherwise semidefinite).
    options : tuple of str
        The choices of a ``"choice"`` key.
    doc, unit : str
        What the key means, and its SI unit (for the reference and error messages).
    """

    kind: str
    default: Any = REQUIRED
    size: str | int | None = None
    positive: bool = False
    nonneg: bool = False
    definite: bool = True
    options: tuple[str, ...] = ()
    doc: str = ""
    unit: str = ""

    @classmethod
    def number(
        cls,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonneg: bool = False,
        integer: bool = False,
        doc: str = "",
        unit: str = "",
    ) -> Key:
        """A finite number (``integer``: a whole number)."""
        return cls(
            "integer" if integer else "number",
            default,
            positive=positive,
            nonneg=nonneg,
            doc=doc,
            unit=unit,
        )

    @classmethod
    def gain(
        cls,
        size: str | int,
        default: Any = REQUIRED,
        *,
        definite: bool = True,
        doc: str = "",
        unit: str = "",
    ) -> Key:
        """A symmetric (size, size) gain: a scalar (times I), a vector (the diagonal) or a
        matrix; positive definite (``definite``) or semidefinite."""
        return cls("gain", default, size=size, definite=definite, doc=doc, unit=unit)

    @classmethod
    def vector(
        cls,
        size: str | int,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonneg: bool = False,
        doc: str = "",
        unit: str = "",
    ) -> Key:
        """A vector of ``size`` finite numbers."""
        return cls(
            "vector", default, size=size, positive=positive, nonneg=nonneg, doc=doc, unit=unit
        )

    @classmethod
    def boolean(cls, default: Any = REQUIRED, *, doc: str = "") -> Key:
        """True or false."""
        return cls("boolean", default, doc=doc)

    @classmethod
    def choice(cls, *options: str, default: Any = REQUIRED, doc: str = "") -> Key:
        """One of ``options``."""
        return cls("choice", default, options=tuple(options), doc=doc)

    # ------------------------------------------------------------------------------------
    def length(self, n: int, p: int) -> int:
        """The size of a gain or vector for n joints and p parameters."""
        return _size(self.size, n, p, "key")

    def check(self, path: str, value: Any, n: int, p: int) -> Any:
        """The scenario value of this key at ``path``, checked (ScenarioError otherwise)."""
        if self.kind == "number":
            return number(positive=self.positive, nonneg=self.nonneg)(path, value)
        if self.kind == "integer":
            return number(positive=self.positive, nonneg=self.nonneg, integer=True)(path, value)
        if self.kind == "boolean":
            return boolean(path, value)
        if self.kind == "choice":
            return choice(*self.options)(path, value)
        if self.kind == "vector":
            return vector(self.length(n, p), positive=self.positive, nonneg=self.nonneg)(
                path, value
            )
        out = matrix_or_vector(self.length(n, p))(path, value)
        try:
            self.convert(path, out, n, p)
        except ModelError as exc:
            raise ScenarioError(f"{path}: {str(exc).removeprefix(path + ' ')}") from None
        return out

    def convert(self, name: str, value: Any, n: int, p: int) -> Any:
        """The value the law receives (ModelError naming ``name`` when it is not one)."""
        if self.kind in ("number", "integer"):
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise ModelError(f"{name} must be a number, got {value!r}")
            v = float(value)
            if not math.isfinite(v):
                raise ModelError(f"{name} must be finite, got {v}")
            if self.positive and v <= 0:
                raise ModelError(f"{name} must be positive, got {v:g}")
            if self.nonneg and v < 0:
                raise ModelError(f"{name} must not be negative, got {v:g}")
            if self.kind == "integer":
                if v != int(v):
                    raise ModelError(f"{name} must be a whole number, got {v:g}")
                return int(v)
            return v
        if self.kind == "boolean":
            if not isinstance(value, (bool, np.bool_)):
                raise ModelError(f"{name} must be true or false, got {value!r}")
            return bool(value)
        if self.kind == "choice":
            if value not in self.options:
                raise ModelError(
                    f"{name} must be one of {', '.join(map(repr, self.options))}, got {value!r}"
                )
            return value
        size = self.length(n, p)
        if self.kind == "vector":
            vec = finite_vector(name, value, size)
            if self.positive and not (vec > 0).all():
                raise ModelError(f"{name} must be positive, got {vec.tolist()}")
            if self.nonneg and not (vec >= 0).all():
                raise ModelError(f"{name} must not be negative, got {vec.tolist()}")
            return vec
        return gain_matrix(name, value, size, definite=self.definite)


def _size(s: object, n: int, p: int, what: str) -> int:
    if s == "n":
        return n
    if s == "p":
        return p
    if isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0:
        return int(s)
    raise LawError(f"a {what} size must be 'n', 'p' or a whole number >= 0, got {s!r}")


def shape_of(shape: Any, n: int, p: int) -> tuple[int, ...]:
    """A declared shape (``"n"``, ``("n", "p")``, ``3``, ``()``) as numbers."""
    if isinstance(shape, (str, int, np.integer)):
        shape = (shape,)
    return tuple(_size(s, n, p, "state part") for s in shape)


# ------------------------------------------------------------------------------------- law
class Law(Controller):
    r"""Base class of a control law declared once (the module docstring says how).

    A subclass sets the class attributes and writes :meth:`output_rate`; the rest is derived::

        class NormalizedGradient(Law):
            name = "normalized"
            keys = {"K": Key.gain("n"), "Ki": Key.gain("n", 0.0, definite=False),
                    "gamma": Key.gain("p", 1.0), "nu": Key.number(1.0, nonneg=True)}

            @staticmethod
            def output_rate(Psi, r, z, P_hat, C, tau, dz, dP_hat):
                ...   # tau of Eqs. (17)-(18), z' = r, P_hat'

    Parameters
    ----------
    model : RobotModel
        The controller's model (structure and regressor).
    A_hat : array_like, optional
        Fixed diagonal guess of A (scenario ``input_scaling_estimate``; default 1).
    filter : ErrorFilter or dict, optional
        H(s) of Eq. (2), or a filter table (``{"lambda": 5.0}``); default 1/(s + 5).
    P_hat0 : array_like, optional
        P_hat(0) (scenario ``initial_parameters``; default zeros).
    **settings
        The law's keys (:attr:`keys`), by name.

    Attributes
    ----------
    name : str
        The law's name in results and reports.
    keys : dict of str to Key
        The law's ``[controller]`` keys beside the common ones (``law``, ``friction``,
        ``filter``, ``input_scaling_estimate`` (A_hat) and ``initial_parameters``
        (P_hat(0))).
    parts : dict of str to shape
        The law's own state after ``z``, ``P_hat`` and the filter's, in order: a shape of
        ``"n"``, ``"p"`` and whole numbers (``()`` is one number, passed as a 1-entry array).
        Its function takes a part ``S`` as ``S`` and its derivative as ``dS``.
    scratch : shape
        The shape of the writable scratch ``W`` (default: none).
    regressor_at : tuple of 3 str
        (u, v, w) of Psi(q, u, v, w): the default ``("qd", "qr_d", "qr_dd")`` is Psi(q, q',
        q_r', q_r'') of Eqs. (5)-(7); each may be a signal of :data:`POINTS` (``"zeros"``:
        the zero vector).
    allocates : bool
        Whether the function makes arrays of its own (``np.empty``, ...). False (the
        default) compiles the loop without reference counting, as the built-in laws are: use
        the scratch ``W`` for work arrays.
    """

    name: ClassVar[str] = ""
    keys: ClassVar[Mapping[str, Key]] = {}
    parts: ClassVar[Mapping[str, Any]] = {}
    scratch: ClassVar[Any] = ()
    regressor_at: ClassVar[tuple[str, str, str]] = ("qd", "qr_d", "qr_dd")
    allocates: ClassVar[bool] = False
    has_kernels = True
    #: set by :func:`law_class` on a class it loaded (where other processes find it again)
    _adaptarm_origin: ClassVar[str]

    def __init__(
        self,
        model: RobotModel,
        *,
        A_hat: npt.ArrayLike = 1.0,
        filter: ErrorFilter | None = None,
        P_hat0: npt.ArrayLike | None = None,
        **settings: Any,
    ) -> None:
        cls = type(self)
        check_declaration(cls)
        # the scenario's names of A_hat and P_hat(0) (a law's own keys keep their names)
        if "input_scaling_estimate" in settings:
            A_hat = settings.pop("input_scaling_estimate")
        if "initial_parameters" in settings:
            if P_hat0 is not None:
                raise ModelError("give initial_parameters or P_hat0, not both")
            P_hat0 = settings.pop("initial_parameters")
        self.law = cls.name
        Controller.__init__(self, model, A_hat=A_hat, filter=filter)
        n, p = self.dof, self.n_parameters
        unknown = [k for k in settings if k not in cls.keys]
        if unknown:
            hint = difflib.get_close_matches(unknown[0], list(cls.keys), n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ModelError(f"{unknown[0]}: unknown key of law {cls.name!r}{extra}")
        values: dict[str, Any] = {}
        for k, key in cls.keys.items():
            if k in settings:
                values[k] = key.convert(k, settings[k], n, p)
            elif key.default is REQUIRED:
                raise ModelError(f"{k}: missing required key of law {cls.name!r}")
            else:
                values[k] = key.convert(k, key.default, n, p)
        #: the law's keys, converted (what :meth:`constants` receives)
        self.settings = values
        self.P_hat0 = (
            np.zeros(p)
            if P_hat0 is None
            else finite_vector("P_hat0 (initial_parameters)", P_hat0, p)
        )
        #: name -> (slice of the state, shape) of each own part
        self.part_slices: dict[str, tuple[slice, tuple[int, ...]]] = {}
        o = self.slice_x_f.stop
        for name, shape in cls.parts.items():
            shp = shape_of(shape, n, p)
            size = int(np.prod(shp, dtype=np.int64))
            self.part_slices[name] = (slice(o, o + size), shp)
            o += size
        self._law_states(o - self.slice_x_f.stop)

    # ------------------------------------------------------------------ what a law writes
    def constants(self, **settings: Any) -> Mapping[str, Any]:
        """The law's constants ``C`` (besides ``A_hat_inv`` and the filter's) from its keys'
        values: by default each key's value under its name. Override to precompute (the
        result is made read-only; numbers, bools and arrays of numbers)."""
        return settings

    def initial(self) -> Mapping[str, Any]:
        """Initial values of the law's own parts (by name; a part not given starts at 0)."""
        return {}

    @staticmethod
    def output_rate(*args: Any) -> None:  # pragma: no cover - every law writes its own
        """tau and the state derivative at one instant, in place; takes its inputs by name
        (module docstring). Plain Python that Numba compiles: loops, indexing and
        arithmetic over the arrays given, nothing returned, no allocation needed."""
        raise NotImplementedError

    # ----------------------------------------------------------------- what adaptarm derives
    def initial_state(self) -> np.ndarray:
        """x(0) = [z = 0, P_hat(0), x_f = 0, parts from :meth:`initial`]."""
        x = np.zeros(self.n_states)
        x[self.slice_P_hat] = self.P_hat0
        given = self.initial()
        for name, value in given.items():
            if name not in self.part_slices:
                raise ModelError(
                    f"initial(): {name!r} is not a state part of law "
                    f"{self.law!r} (parts: {', '.join(self.part_slices) or 'none'})"
                )
            sl, shp = self.part_slices[name]
            v = np.asarray(value, dtype=float)
            if v.size != sl.stop - sl.start:
                raise ModelError(
                    f"initial(): part {name!r} of law {self.law!r} has shape {shp}, got {v.shape}"
                )
            x[sl] = v.ravel()
        return x

    def part(self, x: npt.ArrayLike, name: str) -> np.ndarray:
        """The state part ``name`` (``"z"``, ``"P_hat"`` or an own part) of the state(s) x,
        in its declared shape (rows of x: leading axes)."""
        x = np.asarray(x)
        if name == "z":
            return x[..., self.slice_z]
        if name == "P_hat":
            return x[..., self.slice_P_hat]
        if name not in self.part_slices:
            raise ModelError(f"{name!r} is not a state part of law {self.law!r}")
        sl, shp = self.part_slices[name]
        return x[..., sl].reshape(x.shape[:-1] + shp)

    def result_extra(self, X: np.ndarray, t: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Each own state part over time (Result.extra, by the part's name)."""
        return {name: self.part(X, name).copy() for name in self.part_slices}

    def _make_arrays(self) -> Any:  # the law's own constants_type, not LawArrays
        n, p = self.dof, self.n_parameters
        f = self.filter
        own = dict(self.constants(**self.settings))
        clash = sorted(set(own) & set(COMMON))
        if clash:
            raise LawError(
                f"law {self.law!r}: constants may not be named {', '.join(clash)} (adaptarm's own)"
            )
        Ctype = constants_type(type(self), tuple(own))
        vals: dict[str, Any] = dict(
            law=-1,
            A_hat_inv=self.A_hat_inv,
            c=f.c,
            A_f=f.A_f.reshape(f.order, f.order),
            B_f=f.B_f.reshape(f.order, n),
            C_f=f.C_f.reshape(n, f.order),
            robust=0,
            lower=np.zeros(p),
            upper=np.zeros(p),
        )
        for k, v in own.items():
            vals[k] = _constant(self.law, k, v)
        for k in COMMON[1:-1]:
            if isinstance(vals[k], np.ndarray):
                vals[k] = np.array(vals[k], dtype=float, order="C")
                vals[k].setflags(write=False)
        vals["work"] = np.zeros(shape_of(type(self).scratch, n, p) or (0,))
        return Ctype(**vals)

    def kernel_support(self) -> str | None:
        """None: the compiled engines run every law of this interface (its function compiles,
        :func:`compile_check`)."""
        return None

    def evaluate(
        self,
        t: float,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        ref: Reference,
        x: npt.ArrayLike,
        *,
        _checked: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """tau and x' by the law's compiled function (the one every engine runs), with the
        signals of Eqs. (1)-(3) and Psi at :attr:`regressor_at` from the model."""
        n, p = self.dof, self.n_parameters
        slot = slot_module(type(self))
        rate = slot.user_rate_checked if _checked else slot.user_rate_py
        # Eqs. (1)-(3) as every controller computes them (Controller.kernel_signals)
        C, qa, qda, xa, e, ed, r, qr_d, qr_dd, tau, dx = self.kernel_signals(q, qd, ref, x)
        q_d, qd_d, qdd_d = (
            np.ascontiguousarray(a, dtype=np.float64) for a in (ref.q_d, ref.qd_d, ref.qdd_d)
        )
        sig = {
            "qd": qda,
            "qd_d": qd_d,
            "qdd_d": qdd_d,
            "qr_d": qr_d,
            "qr_dd": qr_dd,
            "zeros": np.zeros(n),
        }
        u, v, w = (sig[k] for k in type(self).regressor_at)
        Psi = np.ascontiguousarray(self.model.regressor(qa, u, v, w), dtype=np.float64)
        rate(
            qa,
            qda,
            q_d,
            qd_d,
            qdd_d,
            e,
            ed,
            r,
            qr_d,
            qr_dd,
            Psi,
            xa[:n],
            xa[n : n + p],
            xa[n + p :],
            C,
            tau,
            dx[:n],
            dx[n : n + p],
            dx[n + p :],
        )
        return tau, dx

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["law_class"] = law_origin(type(self))
        for k, v in self.settings.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        out["P_hat0"] = self.P_hat0.tolist()
        return out

    def __reduce__(self) -> tuple[Any, ...]:
        # a law pickles by its class's origin (a file path or an importable module), so that
        # a worker process loads the same file; its settings travel as given
        return (
            _rebuild,
            (
                law_origin(type(self)),
                self.model,
                self.A_hat,
                self.filter,
                self.P_hat0,
                self.settings,
            ),
        )


def _rebuild(
    origin: str,
    model: RobotModel,
    A_hat: np.ndarray,
    filter: ErrorFilter,
    P_hat0: np.ndarray,
    settings: dict[str, Any],
) -> Law:
    return law_class(origin)(model, A_hat=A_hat, filter=filter, P_hat0=P_hat0, **settings)


def _constant(law: str, name: str, v: object) -> bool | int | float | np.ndarray:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    try:
        a = np.array(v, dtype=float, order="C")
    except (TypeError, ValueError):
        raise LawError(
            f"law {law!r}: constant {name!r} must be a number or an array of numbers, "
            f"got {type(v).__name__}"
        ) from None
    a.setflags(write=False)
    return a


_TYPES: dict[tuple[type[Law], tuple[str, ...]], type] = {}
#: namedtuple() called as a plain function: mypy reads a namedtuple() call as a class
#: statement, which needs a literal name, and these types' names are made from their fields
_tuple_type: Callable[..., type] = namedtuple


def constants_type(cls: type[Law], own: tuple[str, ...]) -> type:
    """The namedtuple type of a law class's ``C`` (the common fields, then its own).

    It lives in the law's slot module (:func:`slot_module`), under a name made of its fields:
    the compiled loops' disk cache names their argument types by module and name, so the type
    must be found again by those in the next process (where this function makes it anew
    before any compiled function of the law is called)."""
    key = (cls, own)
    t = _TYPES.get(key)
    if t is None:
        fields = COMMON[:-1] + own + ("work",)
        slot = slot_module(cls)
        name = "Constants_" + hashlib.sha1(" ".join(fields).encode()).hexdigest()[:12]
        made = getattr(slot, name, None)
        if made is None:
            made = _tuple_type(name, fields)
            made.__module__ = slot.__name__
            setattr(slot, name, made)
        t = _TYPES[key] = made
    return t


def law_at(S: Any, r: int) -> Any:  # pragma: no cover - compiled (its overload below)
    """Run ``r`` of a batch's stacked constants (every field with a leading run axis), as
    the law's own ``C`` type: what the batch loop hands each run's step."""
    raise NotImplementedError("law_at is compiled only")


def _law_at_overload(S: Any, r: Any) -> Any:
    fields = getattr(S, "fields", None)
    if fields is None:
        return None
    ns = {"T": S.instance_class, "Any": Any}
    # the same parameters, annotations included, as this typing function (Numba compares them)
    # (exec inherits this module's postponed annotations: they read 'Any' as here)
    src = (
        "def impl(S: Any, r: Any):\n    return T(" + ", ".join(f"S.{f}[r]" for f in fields) + ")\n"
    )
    exec(src, ns)  # noqa: S102 - generated from the type's own field names
    return ns["impl"]


def _register_law_at() -> None:
    from numba.extending import overload

    overload(law_at)(_law_at_overload)


_register_law_at()


# --------------------------------------------------------------------------- declaration
_CHECKED: dict[type[Law], None] = {}


def check_declaration(cls: type[Law]) -> None:
    """Raise LawError (one line, naming the law's file) when a Law class's declaration is
    wrong: no name, reserved or unknown names, bad shapes, a function whose arguments name
    nothing adaptarm gives."""
    if cls in _CHECKED:
        return
    where = _where(cls)
    if not isinstance(getattr(cls, "name", None), str) or not cls.name:
        raise LawError(f"{where}: the law has no name (set the class attribute name)")
    for what, names in (("key", cls.keys), ("state part", cls.parts)):
        if not isinstance(names, Mapping):
            raise LawError(f"{where}: {what}s must be a dict")
        for k in names:
            if not isinstance(k, str) or not k.isidentifier() or k in RESERVED:
                raise LawError(f"{where}: {what} name {k!r} is reserved or not a Python name")
    for k, key in cls.keys.items():
        if not isinstance(key, Key):
            raise LawError(f"{where}: key {k!r} must be a Key (Key.number, Key.gain, ...)")
    for k, shape in cls.parts.items():
        try:
            shape_of(shape, 1, 1)
        except LawError as exc:
            raise LawError(f"{where}: part {k!r}: {exc}") from None
    try:
        shape_of(cls.scratch, 1, 1)
    except LawError as exc:
        raise LawError(f"{where}: scratch: {exc}") from None
    at = cls.regressor_at
    if not (isinstance(at, tuple) and len(at) == 3 and all(a in POINTS for a in at)):
        raise LawError(f"{where}: regressor_at must be 3 of {', '.join(POINTS)}, got {at!r}")
    fn = inspect.getattr_static(cls, "output_rate")
    if not isinstance(fn, staticmethod):
        raise LawError(f"{where}: output_rate must be a @staticmethod of the law")
    if fn.__func__ is Law.__dict__["output_rate"].__func__:
        raise LawError(f"{where}: the law writes no output_rate")
    bad = [a for a in argument_names(cls) if a not in _known_arguments(cls)]
    if bad:
        hint = difflib.get_close_matches(bad[0], _known_arguments(cls), n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise LawError(
            f"{where}: output_rate takes {bad[0]!r}, which adaptarm does not give{extra}"
        )
    _CHECKED[cls] = None


def argument_names(cls: type[Law]) -> list[str]:
    """The names output_rate takes, in order."""
    sig = inspect.signature(cls.output_rate)
    for prm in sig.parameters.values():
        if prm.kind not in (prm.POSITIONAL_ONLY, prm.POSITIONAL_OR_KEYWORD):
            raise LawError(f"{_where(cls)}: output_rate takes plain named arguments only")
    return list(sig.parameters)


def _known_arguments(cls: type[Law]) -> list[str]:
    own = list(cls.parts)
    return [
        *SIGNALS,
        "Psi",
        "z",
        "P_hat",
        *own,
        "C",
        "W",
        "tau",
        "dz",
        "dP_hat",
        *("d" + k for k in own),
    ]


def _where(cls: type[Law]) -> str:
    try:
        f = inspect.getsourcefile(cls)
    except TypeError:
        f = None
    return f"law {cls.__qualname__} ({f})" if f else f"law {cls.__qualname__}"


# ------------------------------------------------------------------------------- loading
_LOCK = threading.RLock()
#: origin -> class (laws loaded or named in this process)
_CLASSES: dict[str, type[Law]] = {}


def law_origin(cls: type[Law]) -> str:
    """How another process finds a Law class: ``"/abs/path.py:Class"`` for a law loaded from a
    file, ``"package.module:Class"`` for one in an importable module, ``"__main__:Class"``
    for one defined in the running script (this process only)."""
    origin = cls.__dict__.get("_adaptarm_origin")
    if origin is None:
        origin = f"{cls.__module__}:{cls.__qualname__}"
        with _LOCK:
            _CLASSES.setdefault(origin, cls)
    return origin


def resolve_law(spec: str, base_dir: str | os.PathLike | None = None) -> str:
    """A scenario's ``law = "file.py:Class"`` (relative to ``base_dir``) or
    ``"package.module:Class"`` as the origin other processes load: the file's absolute path,
    or the module's name. Raises LawError when it names no Law class."""
    path, _, name = spec.rpartition(":")
    if not path or not name:
        raise LawError(
            f"controller.law: {spec!r} is neither a built-in law nor 'file.py:Class' "
            "or 'package.module:Class'"
        )
    if path.endswith(".py") or os.sep in path or "/" in path:
        full = Path(base_dir or os.getcwd()) / os.path.expanduser(path)
        spec = f"{os.path.abspath(full)}:{name}"
    law_class(spec)
    return spec


def load_law(spec: str, base_dir: str | os.PathLike | None = None) -> type[Law]:
    """The Law class that ``spec`` names as a scenario's ``law`` would: ``"file.py:Class"``
    (relative to ``base_dir``, default the working folder) or ``"package.module:Class"``.

    Raises
    ------
    LawError
        One line naming the file and what is wrong with it.
    """
    return law_class(resolve_law(spec, base_dir))


def law_class(origin: str) -> type[Law]:
    """The Law class of an origin (:func:`law_origin`, :func:`resolve_law`), loaded once per
    process (a file is loaded again when its content changes). Raises LawError."""
    with _LOCK:
        path, _, name = origin.rpartition(":")
        is_file = path.endswith(".py") or os.path.isabs(path)
        if is_file:
            # a regular file only, bounded (a named pipe never blocks, a device is never read)
            data = read_input(path, what="law file", limit=LAW_FILE_LIMIT, error=LawError)
            digest = hashlib.sha1(data).hexdigest()[:16]
            key = f"{origin}@{digest}"
        else:
            key = origin
        cls = _CLASSES.get(key)
        if cls is not None:
            return cls
        if is_file:
            module = _load_file(Path(path), data, digest)
            where = f"law file {path}"
        else:
            if path == "__main__" and name and origin not in _CLASSES:
                raise LawError(
                    f"law {name} is defined in the running script, which another "
                    "process cannot import: put it in a file and name it as "
                    f"'file.py:{name}'"
                )
            try:
                module = importlib.import_module(path)
            except Exception as exc:  # noqa: BLE001 - the user's module: one line, named
                raise LawError(
                    f"law module {path}: cannot be imported ({type(exc).__name__}: {exc})"
                ) from None
            where = f"law module {path}"
        obj: object = module
        for part in name.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                have = [
                    k
                    for k, v in vars(module).items()
                    if isinstance(v, type) and issubclass(v, Law) and v is not Law
                ]
                hint = difflib.get_close_matches(name, have, n=1)
                extra = (
                    f" (did you mean {hint[0]!r}?)"
                    if hint
                    else f"; it has {', '.join(have)}"
                    if have
                    else ""
                )
                raise LawError(f"{where}: has no class {name!r}{extra}")
        if not (isinstance(obj, type) and issubclass(obj, Law)) or obj is Law:
            raise LawError(f"{where}: {name} is not a subclass of adaptarm.control.Law")
        obj._adaptarm_origin = origin
        check_declaration(obj)
        _CLASSES[key] = obj
        _CLASSES.setdefault(origin, obj)
        return obj


def _load_file(path: Path, data: bytes, digest: str) -> ModuleType:
    """Import a law file under a private module name (its digest): a changed file is a new
    module."""
    modname = f"adaptarm_user_law_{digest}"
    if modname in sys.modules:
        return sys.modules[modname]
    try:
        code = compile(data, str(path), "exec")
    except SyntaxError as exc:
        raise LawError(f"law file {path}: syntax error at line {exc.lineno}: {exc.msg}") from None
    spec = importlib.util.spec_from_loader(modname, loader=None, origin=str(path))
    assert spec is not None  # (None only for a loader that cannot say it is a package)
    module = importlib.util.module_from_spec(spec)
    module.__file__ = str(path)
    sys.modules[modname] = module
    try:
        exec(code, module.__dict__)  # noqa: S102 - the user's law file, named by them
    except Exception as exc:  # noqa: BLE001 - the user's code: one line, named
        del sys.modules[modname]
        raise LawError(f"law file {path}: {type(exc).__name__} while loading it: {exc}") from None
    return module


# ---------------------------------------------------------------------------- compiling
_SLOTS: dict[type[Law], ModuleType] = {}


def law_digest(cls: type[Law]) -> str:
    """Hash of what a law's compiled code depends on: its class's source file (or source)
    and name, and this module."""
    h = hashlib.sha1()
    try:
        f = inspect.getsourcefile(cls)
        h.update(Path(f).read_bytes() if f else inspect.getsource(cls).encode())
    except (OSError, TypeError):
        h.update(inspect.getsource(cls.output_rate).encode())
    h.update(cls.__qualname__.encode())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:16]


def slot_source(cls: type[Law]) -> str:
    """The generated module that fills the law slot of the controller's step template
    (:mod:`adaptarm.control._step`'s ``LAW`` line) for one Law class: the regressor point,
    the call of its function with the state parts cut out by the declared layout, a compiled
    entry for the Python engines, and the batch's ``law_at``."""
    origin = law_origin(cls)
    args = argument_names(cls)
    u, v, w = cls.regressor_at
    zeros = "zeros" in (u, v, w)
    pt = ["a" if s == "zeros" else s for s in (u, v, w)]
    L = [
        f"# generated by adaptarm.control.law for {origin}; law {law_digest(cls)}",
        "from numba import njit",
        "from adaptarm.control.law import law_class, law_at",
        f"_Law = law_class({origin!r})",
        "_rate = njit(inline='always')(_Law.output_rate)",
        "USER = True",
        f"ALLOCATES = {bool(cls.allocates)}",
        "",
        "",
        "@njit(inline='always', cache=True)",
        "def user_point(q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, a):",
    ]
    if zeros:
        L += ["    for i in range(a.shape[0]):", "        a[i] = 0.0"]
    L += [f"    return {pt[0]}, {pt[1]}, {pt[2]}", "", ""]
    head = (
        "q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, Psi, z, P_hat, x_f, C, tau, dz, "
        "dP_hat, dx_f"
    )
    L += [
        "@njit(inline='always', cache=True)",
        f"def user_rate({head}):",
        "    n = q.shape[0]",
        "    p = P_hat.shape[0]",
        "    o = C.A_f.shape[0]",
        "    W = C.work",
    ]
    for name, shape in cls.parts.items():
        dims = _shape_code(shape)
        size = " * ".join(dims) if dims else "1"
        L += [f"    {name} = x_f[o:o + {size}]", f"    d{name} = dx_f[o:o + {size}]"]
        if len(dims) > 1:
            L += [
                f"    {name} = {name}.reshape(({', '.join(dims)},))",
                f"    d{name} = d{name}.reshape(({', '.join(dims)},))",
            ]
        L += [f"    o += {size}"]
    L += [
        f"    _rate({', '.join(args)})",
        "",
        "",
        f"@njit(cache=True, _nrt={bool(cls.allocates)})",
        f"def user_rate_py({head}):",
        f"    user_rate({head})",
        "",
        "",
        "# the same with every index checked: what compile_check runs once",
        f"@njit(cache=True, boundscheck=True, _nrt={bool(cls.allocates)})",
        f"def user_rate_checked({head}):",
        f"    user_rate({head})",
        "",
    ]
    return "\n".join(L) + "\n"


def _shape_code(shape: Any) -> list[str]:
    if isinstance(shape, (str, int, np.integer)):
        shape = (shape,)
    return [str(s) for s in shape]


def slot_module(cls: type[Law]) -> ModuleType:
    """The generated law-slot module of a Law class (once per process; cached on disk under
    the law's digest, so editing the file recompiles it and nothing else)."""
    mod = _SLOTS.get(cls)
    if mod is not None:
        return mod
    from ..jit.binding import install

    with _LOCK:
        mod = _SLOTS.get(cls)
        if mod is None:
            check_declaration(cls)
            name = f"adaptarm_law_{_ident(cls.__qualname__)}_{law_digest(cls)}"
            mod = install(name, slot_source(cls), f"adaptarm_law_{_ident(cls.__qualname__)}_")
            _SLOTS[cls] = mod
    return mod


def _ident(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s)


_COMPILED: dict[type[Law], None] = {}


def compile_check(law: Law) -> None:
    """Compile the law's function for its state's types and run it once at x(0) on small
    signals with every index checked, so that a function Numba cannot compile, an index
    outside an array or a wrong size is one line (LawError naming the file) when the law is
    named, not in the middle of a run."""
    cls = type(law)
    if cls in _COMPILED:
        return
    n = law.dof
    rng = np.random.default_rng(0)
    q, qd, q_d, qd_d, qdd_d = 0.1 * rng.standard_normal((5, n))
    try:
        tau, dx = law.evaluate(
            0.0, q, qd, Reference(q_d, qd_d, qdd_d), law.initial_state(), _checked=True
        )
    except LawError:
        raise
    except Exception as exc:  # noqa: BLE001 - Numba's typing errors: the first line, named
        first = next((ln for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        raise LawError(
            f"{_where(cls)}: output_rate does not compile or run: {first.strip()}"
        ) from None
    _COMPILED[cls] = None


__all__ = [
    "Law",
    "Key",
    "LawError",
    "REQUIRED",
    "SIGNALS",
    "POINTS",
    "load_law",
    "law_class",
    "law_origin",
    "resolve_law",
    "slot_module",
    "compile_check",
    "constants_type",
    "law_at",
]
