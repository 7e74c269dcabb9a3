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

import numba
import numpy as np
import numpy.typing as npt
from numba.experimental import structref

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
    + ("z", "P_hat", "x_f", "Psi", "C", "W", "tau", "dz", "dP_hat", "dx_f", "t", "a")
    + ("points", "probes", "probe_step", "probe_points", "probe_values")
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
    regressor_point : staticmethod, optional
        Psi's point computed by the law, in place of ``regressor_at``: takes signals, ``C``,
        ``W`` and ``a`` (a writable n-vector) by name, returns ``(u, v, w)`` (computed
        torque's (q', q', a) with a = q_d'' + K_v e' + K_p e).
    probes : int
        Further regressor evaluations per instant (default 0). ``probe_points`` (a
        staticmethod taking signals, ``C``, ``W`` and ``points`` by name) writes evaluation
        k's (q, u, v, w) into ``points[k]`` (shape (probes, 4, n)) and returns a number;
        ``output_rate`` may then take ``probes`` (the evaluations, (probes, n, p)) and
        ``probe_step`` (that number).
    allocates : bool
        Whether the function makes arrays of its own (``np.empty``, ...). False (the
        default) compiles the loop without reference counting, as the built-in laws are: use
        the scratch ``W`` for work arrays.

    Notes
    -----
    A last part may be of free size (``...``): :meth:`rest_size` gives its size for the
    law's settings. The built-in laws are Laws too (:class:`BuiltinLaw`), compiled together in
    two slots (:meth:`law_set`) and chosen by ``C.law`` (:attr:`law_codes`).
    """

    name: ClassVar[str] = ""
    keys: ClassVar[Mapping[str, Key]] = {}
    parts: ClassVar[Mapping[str, Any]] = {}
    scratch: ClassVar[Any] = ()
    regressor_at: ClassVar[tuple[str, str, str]] = ("qd", "qr_d", "qr_dd")
    #: optional ``@staticmethod regressor_point(...) -> (u, v, w)``: Psi's point computed by
    #: the law (inputs by name: the signals, ``C``, ``W`` and ``a``, a writable n-vector it may
    #: fill and return); it replaces :attr:`regressor_at`
    regressor_point: ClassVar[Any] = None
    #: how many more regressor evaluations the law needs per instant (``probes``, below)
    probes: ClassVar[int] = 0
    #: with ``probes`` > 0: ``@staticmethod probe_points(...) -> float``, which writes the
    #: points into ``points`` (probes, 4, n): evaluation k is Psi(points[k, 0], points[k, 1],
    #: points[k, 2], points[k, 3]); what it returns reaches output_rate as ``probe_step``,
    #: and the evaluations as ``probes`` (probes, n, p)
    probe_points: ClassVar[Any] = None
    #: optional ``@staticmethod probe_storage(C) -> (points, values)``: where the probes' points
    #: and values live in the law's constants (default: adaptarm's own, two arrays of ``C``)
    probe_storage: ClassVar[Any] = None
    allocates: ClassVar[bool] = False
    has_kernels = True
    #: the values of ``C.law`` this class runs under in a law set compiled together (the
    #: built-in laws: :data:`adaptarm.control.catalogue.BUILTIN_LAW_SETS`); -1 for a law alone
    law_codes: ClassVar[tuple[int, ...]] = (-1,)
    #: True on adaptarm's built-in laws (compiled together, pickled as objects)
    builtin: ClassVar[bool] = False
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
            shp = (self.rest_size(),) if shape is ... else shape_of(shape, n, p)
            size = int(np.prod(shp, dtype=np.int64))
            self.part_slices[name] = (slice(o, o + size), shp)
            o += size
        self._law_states(o - self.slice_x_f.stop)

    @classmethod
    def law_set(cls) -> tuple[type[Law], ...]:
        """The laws compiled together with this one (one slot, dispatched on ``C.law``): a law
        alone, or a set of the built-in laws."""
        return (cls,)

    def rest_size(self) -> int:
        """The size of a last state part declared of free size (``...``): a law that declares
        one says here how large it is for its settings."""
        raise LawError(
            f"{_where(type(self))}: a part of free size (...) needs the law's rest_size()"
        )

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
        if _own_probe_storage(type(self)):
            n_probes = int(type(self).probes)
            vals["probe_points"] = np.zeros((n_probes, 4, n))
            vals["probe_values"] = np.zeros((n_probes, n, p))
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
        """tau and x' by the law's compiled functions (the ones every engine runs), with the
        signals of Eqs. (1)-(3), and Psi at the law's point (and at its probes) from the
        model's regressor."""
        f64 = np.float64
        tau, dx, _ = self._at(
            np.ascontiguousarray(q, dtype=f64),
            np.ascontiguousarray(qd, dtype=f64),
            np.ascontiguousarray(ref.q_d, dtype=f64),
            np.ascontiguousarray(ref.qd_d, dtype=f64),
            np.ascontiguousarray(ref.qdd_d, dtype=f64),
            np.ascontiguousarray(x, dtype=f64),
            self._entries(_checked),
        )
        return tau, dx

    def trace(
        self,
        t: npt.ArrayLike,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        ref: Reference,
        X: npt.ArrayLike,
        *,
        output: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """e, r (Eqs. 1-2) and tau at each of the N times t, by the functions of
        :meth:`evaluate` (one signals evaluation per time serves e, r and tau)."""
        f64 = np.float64
        q, qd, X = (np.ascontiguousarray(a, dtype=f64) for a in (q, qd, X))
        q_d, qd_d, qdd_d = (np.ascontiguousarray(a, dtype=f64) for a in ref)
        N, n = q.shape
        e = np.empty((N, n))
        r = np.empty((N, n))
        tau = np.empty((N, n)) if output else None
        entries = self._entries(False)
        for k in range(N):
            tau_k, _, E = self._at(q[k], qd[k], q_d[k], qd_d[k], qdd_d[k], X[k], entries)
            e[k] = E[0]
            r[k] = E[2]
            if tau is not None:
                tau[k] = tau_k
        return e, r, tau

    def _entries(self, checked: bool) -> tuple[Any, ...]:
        """The law's compiled entries for the Python engines (its slot module's, for its
        group) and its constants held once."""
        cls = type(self)
        got: tuple[Any, ...] | None = self.__dict__.get("_slot")
        if got is None:
            slot = slot_module(cls.law_set())
            g = _group_index(cls.law_set(), cls)  # its branch's own compiled entries
            entries = (getattr(slot, f"law_{k}_{g}") for k in ("point_py", "probes_py"))
            rates = (getattr(slot, f"law_rate_{k}_{g}") for k in ("py", "checked"))
            got = self._slot = (slot, slot.hold(self.arrays()), *entries, *rates)
        return got[:4] + (got[5] if checked else got[4],)

    def _at(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        q_d: np.ndarray,
        qd_d: np.ndarray,
        qdd_d: np.ndarray,
        x: np.ndarray,
        entries: tuple[Any, ...],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tau, x' and the signals E = (e, e', r, q_r', q_r'', a) at one point (C-contiguous
        float arrays), by the law's compiled functions."""
        slot, H, point_py, probes_py, rate = entries
        cls = type(self)
        n = self.dof
        # the signals of Eqs. (1)-(3) into E = (e, e', r, q_r', q_r'', a) and x_f' into dx
        E = np.empty((6, n))
        tau = np.empty(n)
        dx = np.empty(self.n_states)
        slot.law_signals_py(q, qd, q_d, qd_d, qdd_d, x, H, E, dx)
        if cls.regressor_point is not None:
            # (writable arrays: the function may return its own a beside them)
            qv = qd if qd.flags.writeable else qd.copy()
            u, v, w = point_py(q, qv, q_d, qd_d, qdd_d, E, H)
        else:
            named = dict(qd=qd, qd_d=qd_d, qdd_d=qdd_d, qr_d=E[3], qr_dd=E[4], zeros=E[5])
            if "zeros" in cls.regressor_at:
                E[5] = 0.0
            u, v, w = (named[k] for k in cls.regressor_at)
        reg = self.model.regressor
        Psi = np.ascontiguousarray(reg(q, u, v, w), dtype=np.float64)
        step = 0.0
        if cls.probes:
            count, step = probes_py(q, qd, q_d, qd_d, qdd_d, E, H)
            points, values = slot.law_probe_storage_py(H)
            for k in range(count):
                values[k] = reg(*points[k])
        rate(q, qd, q_d, qd_d, qdd_d, E, Psi, x, H, tau, dx, step)
        return tau, dx, E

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


class BuiltinLaw(Law):
    """Base of adaptarm's built-in laws: declared as any :class:`Law` is (their functions,
    state parts and regressor points), compiled together in the slot of their set
    (:data:`adaptarm.control.catalogue.BUILTIN_LAW_SETS`, chosen by ``C.law``), their constants one
    :data:`~adaptarm.control.kernels.LawArrays` shared by all. Each builds itself from its own
    constructor arguments (not :attr:`Law.keys`) and describes and pickles itself as a plain
    controller."""

    builtin = True
    __init__ = Controller.__init__
    kernel_support = Controller.kernel_support
    describe = Controller.describe
    initial_state = Controller.initial_state
    __reduce__ = object.__reduce__  # type: ignore[assignment]

    def __getstate__(self) -> dict[str, Any]:
        # without the compiled slot and its held constants (this process's objects)
        return {k: v for k, v in self.__dict__.items() if k != "_slot"}

    @classmethod
    def law_set(cls) -> tuple[type[Law], ...]:
        """Its set of :data:`adaptarm.control.catalogue.BUILTIN_LAW_SETS`: the built-in laws
        that probe, or the others."""
        from .catalogue import BUILTIN_LAW_SETS, law_set_index

        return BUILTIN_LAW_SETS[law_set_index(cls)]

    @property
    def part_slices(self) -> dict[str, tuple[slice, tuple[int, ...]]]:  # type: ignore[override]
        """name -> (slice of the state, shape) of each own part (a free-size last part: the
        rest of the state)."""
        out: dict[str, tuple[slice, tuple[int, ...]]] = {}
        o = self.slice_x_f.stop
        for name, shape in type(self).parts.items():
            if shape is ...:
                size = self.n_states - o
                shp: tuple[int, ...] = (size,)
            else:
                shp = shape_of(shape, self.dof, self.n_parameters)
                size = int(np.prod(shp, dtype=np.int64))
            out[name] = (slice(o, o + size), shp)
            o += size
        return out

    def result_extra(self, X: np.ndarray, t: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """None of the raw state parts (a built-in law says what it identifies itself)."""
        return {}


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


@structref.register
class _HeldType(numba.types.StructRef):
    def preprocess_fields(self, fields: Any) -> tuple[Any, ...]:
        return tuple((name, numba.types.unliteral(typ)) for name, typ in fields)


class Held(structref.StructRefProxy):
    """A law's constants ``C`` held in one compiled structure: what the Python engines pass to
    the law's compiled entries, one object to unbox per call instead of every field of ``C``
    (made by the law slot's ``hold``)."""


structref.define_proxy(Held, _HeldType, ["C"])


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
        probe = ("probe_points", "probe_values") if _own_probe_storage(cls) else ()
        fields = COMMON[:-1] + own + probe + ("work",)
        slot = slot_module(cls.law_set())
        # (named by its slot too: Numba knows a type by its printed name, and the Held
        # structure of two laws' constants with the same fields must not be one type)
        label = " ".join((slot.__name__, *fields))
        name = "Constants_" + hashlib.sha1(label.encode()).hexdigest()[:12]
        made = getattr(slot, name, None)
        if made is None:
            made = _tuple_type(name, fields)
            made.__module__ = slot.__name__
            setattr(slot, name, made)
        t = _TYPES[key] = made
    return t


def _own_probe_storage(cls: type[Law]) -> bool:
    """Whether the law's probes live in two arrays of its ``C`` that adaptarm makes."""
    return bool(cls.probes) and cls.probe_storage is None


#: the fields of a law's constants that its compiled code writes (a batch stacks them writable)
WRITABLE = ("work", "probe_points", "probe_values")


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
    part_names = list(cls.parts)
    for k, shape in cls.parts.items():
        if shape is ...:
            if k != part_names[-1]:
                raise LawError(f"{where}: part {k!r}: only the last part may be of free size")
            continue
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
    n_probes = cls.probes
    if isinstance(n_probes, bool) or not isinstance(n_probes, int) or n_probes < 0:
        raise LawError(f"{where}: probes must be a whole number >= 0, got {n_probes!r}")
    for what in ("regressor_point", "probe_points", "probe_storage"):
        got = inspect.getattr_static(cls, what)
        if got is not None and not isinstance(got, staticmethod):
            raise LawError(f"{where}: {what} must be a @staticmethod of the law")
    if n_probes and cls.probe_points is None:
        raise LawError(f"{where}: a law with probes writes their points in probe_points")
    for what in ("output_rate", "regressor_point", "probe_points"):
        if getattr(cls, what) is None:
            continue
        known = _known_arguments(cls, what)
        bad = [a for a in argument_names(cls, what) if a not in known]
        if bad:
            hint = difflib.get_close_matches(bad[0], known, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise LawError(f"{where}: {what} takes {bad[0]!r}, which adaptarm does not give{extra}")
    _CHECKED[cls] = None


def argument_names(cls: type[Law], what: str = "output_rate") -> list[str]:
    """The names a law's function (``output_rate``, ``regressor_point``, ``probe_points``)
    takes, in order."""
    sig = inspect.signature(getattr(cls, what))
    for prm in sig.parameters.values():
        if prm.kind not in (prm.POSITIONAL_ONLY, prm.POSITIONAL_OR_KEYWORD):
            raise LawError(f"{_where(cls)}: {what} takes plain named arguments only")
    return list(sig.parameters)


def _known_arguments(cls: type[Law], what: str = "output_rate") -> list[str]:
    if what == "regressor_point":
        return [*SIGNALS, "C", "W", "a"]
    if what == "probe_points":
        return [*SIGNALS, "C", "W", "points"]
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
        *(("probes", "probe_step") if cls.probes else ()),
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
_SLOTS: dict[tuple[type[Law], ...], ModuleType] = {}

#: the arguments of the slot's functions (what the controller's step template passes)
_SIG_POINT = "q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, a, C"
_SIG_PROBES = "q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, C"
_SIG_RATE = (
    "q, qd, q_d, qd_d, qdd_d, e, ed, r, qr_d, qr_dd, Psi, z, P_hat, x_f, C, tau, dz, dP_hat, "
    "dx_f, probe_step"
)


_DIGESTS: dict[tuple[type[Law], ...], str] = {}


def law_digest(classes: tuple[type[Law], ...]) -> str:
    """Hash of what a law set's compiled code depends on: each class's name and source file
    (or source), this module (the slot's template) and every adaptarm module those import,
    transitively (:func:`adaptarm.jit.binding.source_closure`; an edit elsewhere in the package
    keeps the slot, as it keeps the loops). Once per process."""
    got = _DIGESTS.get(classes)
    if got is not None:
        return got
    from ..jit.binding import files_digest, source_closure

    h = hashlib.sha1()
    files = [Path(__file__).resolve()]
    for cls in classes:
        h.update(cls.__qualname__.encode())
        try:
            f = inspect.getsourcefile(cls)
        except TypeError:
            f = None
        if f and os.path.isfile(f):
            files.append(Path(f).resolve())
        else:
            h.update(inspect.getsource(cls.output_rate).encode())
    h.update(files_digest(source_closure(dict.fromkeys(files))).encode())
    got = _DIGESTS[classes] = h.hexdigest()[:16]
    return got


def _group_key(cls: type[Law]) -> tuple[Any, ...]:
    return (
        cls.output_rate,
        cls.regressor_point,
        None if cls.regressor_point is not None else cls.regressor_at,
        cls.probes,
        cls.probe_points,
        cls.probe_storage,
        tuple(cls.parts.items()),
    )


def _groups(classes: tuple[type[Law], ...]) -> list[tuple[tuple[int, ...], type[Law]]]:
    """The law set's branches: classes with the same functions and layout share one (their
    codes together), in the order of first appearance."""
    out: dict[tuple[Any, ...], tuple[list[int], type[Law]]] = {}
    for cls in classes:
        check_declaration(cls)
        codes, _ = out.setdefault(_group_key(cls), ([], cls))
        codes += [c for c in cls.law_codes if c not in codes]
    return [(tuple(codes), cls) for codes, cls in out.values()]


def _group_index(classes: tuple[type[Law], ...], cls: type[Law]) -> int:
    """The branch of ``cls`` in its law set (:func:`_groups`): the index of its entries
    ``law_rate_py_<g>``... in the set's slot."""
    keys = list(dict.fromkeys(_group_key(c) for c in classes))
    return keys.index(_group_key(cls))


def _call(fn: str, cls: type[Law], what: str, given: Mapping[str, str]) -> str:
    return f"{fn}({', '.join(given.get(a, a) for a in argument_names(cls, what))})"


def slot_source(classes: tuple[type[Law], ...]) -> str:
    """The generated module that fills the law slot of the controller's step template
    (:mod:`adaptarm.control._step`'s ``LAW`` line) for a law set: one law, or a set of the
    built-in laws compiled together and chosen by ``C.law``. Its functions: ``law_point`` (Psi's
    point), ``law_probes`` and ``law_probe_storage`` (further regressor evaluations),
    ``law_rate`` (tau and the state derivative, the state parts cut out of x by each law's
    declared layout), their compiled entries for the Python engines (``*_py``), a
    bounds-checked ``law_rate_checked`` (what :func:`compile_check` runs once), and the batch's
    ``law_at``."""
    groups = _groups(classes)
    many = len(groups) > 1
    L = [
        "# generated by adaptarm.control.law for "
        + ", ".join(law_origin(c) for c in classes)
        + f"; law {law_digest(classes)}",
        "from numba import njit",
        "from adaptarm.control.kernels import filter_signals_jit as filter_signals",
        "from adaptarm.control.law import Held, law_class, law_at",
    ]
    for g, (_, cls) in enumerate(groups):
        L += [f"_L{g} = law_class({law_origin(cls)!r})"]
        L += [f"_rate{g} = njit(inline='always')(_L{g}.output_rate)"]
        if cls.regressor_point is not None:
            L += [f"_point{g} = njit(inline='always')(_L{g}.regressor_point)"]
        if cls.probes:
            L += [f"_probe{g} = njit(inline='always')(_L{g}.probe_points)"]
            if cls.probe_storage is not None:
                L += [f"_storage{g} = njit(inline='always')(_L{g}.probe_storage)"]
    probing = [g for g, (_, c) in enumerate(groups) if c.probes]
    L += [
        f"ALLOCATES = {any(c.allocates for _, c in groups)}",
        "#: whether a law of the set evaluates the regressor at further points",
        f"PROBES = {bool(probing)}",
        "",
        "",
    ]

    def point(g: int, cls: type[Law]) -> list[str]:
        if cls.regressor_point is not None:
            return [f"return {_call(f'_point{g}', cls, 'regressor_point', {'W': 'C.work'})}"]
        u, v, w = ("a" if s == "zeros" else s for s in cls.regressor_at)
        zero = ["for i in range(a.shape[0]):", "    a[i] = 0.0"]
        return (zero if "zeros" in cls.regressor_at else []) + [f"return {u}, {v}, {w}"]

    def storage(g: int, cls: type[Law]) -> str:
        if cls.probe_storage is not None:
            return f"_storage{g}(C)"
        return "C.probe_points, C.probe_values"

    def probes(g: int, cls: type[Law]) -> list[str]:
        if not cls.probes:
            return ["return 0, 0.0"]
        call = _call(f"_probe{g}", cls, "probe_points", {"W": "C.work", "points": "points"})
        return [f"points, values = {storage(g, cls)}", f"return {int(cls.probes)}, {call}"]

    def rate(g: int, cls: type[Law]) -> list[str]:
        takes = set(argument_names(cls, "output_rate"))
        sizes = {d for sh in cls.parts.values() if sh is not ... for d in _shape_code(sh)}
        out = ["n = q.shape[0]"] if "n" in sizes else []
        out += ["p = P_hat.shape[0]"] if "p" in sizes else []
        out += ["o = C.A_f.shape[0]"] if cls.parts else []
        out += ["W = C.work"] if "W" in takes else []
        if "probes" in takes:
            out += [f"points, probes = {storage(g, cls)}"]
        for name, shape in cls.parts.items():
            if shape is ...:
                out += [f"{name} = x_f[o:]", f"d{name} = dx_f[o:]"]
                continue
            dims = _shape_code(shape)
            size = " * ".join(dims) if dims else "1"
            out += [f"{name} = x_f[o:o + {size}]", f"d{name} = dx_f[o:o + {size}]"]
            if len(dims) > 1:
                out += [
                    f"{name} = {name}.reshape(({', '.join(dims)},))",
                    f"d{name} = d{name}.reshape(({', '.join(dims)},))",
                ]
            out += [f"o += {size}"]
        return out + [_call(f"_rate{g}", cls, "output_rate", {})]

    kinds = (
        ("law_point", _SIG_POINT, point, "return "),
        ("law_probes", _SIG_PROBES, probes, "return "),
        ("law_rate", _SIG_RATE, rate, ""),
    )
    # each group's functions (inlined), then the set's: a branch on C.law per group, the
    # first group (the paper's law among the built-ins) the default
    for fn, sig, body, ret in kinds:
        for g, (_, cls) in enumerate(groups):
            L += ["@njit(inline='always', cache=True)", f"def {fn}_{g}({sig}):"]
            L += ["    " + ln for ln in body(g, cls)] + ["", ""]
        L += ["@njit(inline='always', cache=True)", f"def {fn}({sig}):"]
        order = list(range(1, len(groups))) + [0]
        for k, g in enumerate(order):
            call = f"{ret}{fn}_{g}({sig})"
            if not many:
                L += [f"    {call}"]
            elif k == len(order) - 1:
                L += ["    else:", f"        {call}"]
            else:
                cond = " or ".join(f"C.law == {c}" for c in groups[g][0])
                L += [f"    {'if' if k == 0 else 'elif'} {cond}:", f"        {call}"]
        L += ["", ""]
    L += ["@njit(inline='always', cache=True)", "def law_probe_storage(C):"]
    if probing:
        g = probing[0]
        L += [f"    return {storage(g, groups[g][1])}", "", ""]
    else:
        L += ["    return None, None  # (never compiled: no law of the set probes)", "", ""]
    L += [
        "# compiled entries for the Python engines, one per group (a law compiles only its",
        "# own): the constants come held (Held, one object to unbox per call), the signals as",
        "# rows of E = (e, e', r, q_r', q_r'', a)",
        "",
        "",
        "@njit(cache=True)",
        "def hold(C):",
        "    return Held(C)",
        "",
        "",
        "@njit(cache=True)",
        "def law_signals_py(q, qd, q_d, qd_d, qdd_d, x, H, E, dx):",
        "    C = H.C",
        "    o = q.shape[0] + C.lower.shape[0]",
        "    filter_signals(q, qd, q_d, qd_d, qdd_d, x[o:], C.c, C.A_f, C.B_f, C.C_f, E[0], E[1],",
        "                   E[2], E[3], E[4], dx[o:])",
        "",
        "",
        "@njit(cache=True)",
        "def law_probe_storage_py(H):",
        "    return law_probe_storage(H.C)",
        "",
        "",
    ]
    for g in range(len(groups)):
        L += [
            "@njit(cache=True)",
            f"def law_point_py_{g}(q, qd, q_d, qd_d, qdd_d, E, H):",
            f"    return law_point_{g}(q, qd, q_d, qd_d, qdd_d, E[0], E[1], E[2], E[3], E[4], "
            "E[5], H.C)",
            "",
            "",
            "@njit(cache=True)",
            f"def law_probes_py_{g}(q, qd, q_d, qd_d, qdd_d, E, H):",
            f"    return law_probes_{g}(q, qd, q_d, qd_d, qdd_d, E[0], E[1], E[2], E[3], E[4], "
            "H.C)",
            "",
            "",
        ]
        for name, opts in (("law_rate_py", ""), ("law_rate_checked", ", boundscheck=True")):
            L += [
                f"@njit(cache=True{opts})",
                f"def {name}_{g}(q, qd, q_d, qd_d, qdd_d, E, Psi, x, H, tau, dx, probe_step):",
                "    n = q.shape[0]",
                "    p = Psi.shape[1]",
                f"    law_rate_{g}(q, qd, q_d, qd_d, qdd_d, E[0], E[1], E[2], E[3], E[4], Psi,",
                "                 x[:n], x[n:n + p], x[n + p:], H.C, tau, dx[:n], dx[n:n + p],",
                "                 dx[n + p:], probe_step)",
                "",
                "",
            ]
    return "\n".join(L) + "\n"


def _shape_code(shape: Any) -> list[str]:
    if isinstance(shape, (str, int, np.integer)):
        shape = (shape,)
    return [str(s) for s in shape]


def slot_module(classes: tuple[type[Law], ...] | type[Law]) -> ModuleType:
    """The generated law-slot module of a law set (:meth:`Law.law_set`; a class: its set),
    once per process, cached on disk under the set's digest, so editing a law's file
    recompiles it and nothing else."""
    if isinstance(classes, type):
        classes = classes.law_set()
    mod = _SLOTS.get(classes)
    if mod is not None:
        return mod
    from ..jit.binding import install

    with _LOCK:
        mod = _SLOTS.get(classes)
        if mod is None:
            # a built-in set by its first law's name: each set's files are a family of their
            # own (installing one never removes the other's as stale)
            first = classes[0]
            stem = f"builtin_{_ident(first.name)}" if first.builtin else _ident(first.__qualname__)
            name = f"adaptarm_law_{stem}_{law_digest(classes)}"
            mod = install(name, slot_source(classes), f"adaptarm_law_{stem}_")
            _SLOTS[classes] = mod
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
    if cls in _COMPILED or cls.builtin:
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
    "BuiltinLaw",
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
