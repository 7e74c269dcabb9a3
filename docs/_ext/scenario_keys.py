"""The scenario key reference, generated from the scenario schema itself.

The schema (:mod:`adaptarm.scenario.schema`) is code: each section's validator walks its table
with :class:`adaptarm.fields.Section`, taking each key with a value check and a default, and
naming with :meth:`~adaptarm.fields.Section.only` the keys that exist but apply elsewhere. This
module runs those validators under a recording ``Section`` over a set of probe scenarios that
it grows by itself: starting from the smallest valid scenario, it tries every option of every
``choice`` key, turns every off-by-default boolean on and fills every optional table, filling
each required key it meets with a value its check accepts. What the validators took is what
the schema accepts; nothing here lists keys by hand. :mod:`scenario_units` adds the unit and a
short meaning of each key (the schema has neither), and the tests check that the two agree.

Plain Python: it imports adaptarm but not Sphinx, so the tests can call :func:`collect` and
:func:`reference_rst` without the docs tools. The Sphinx directive is in ``adaptarm_docs.py``.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import os
import sys
import warnings
from typing import Any, Callable

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from scenario_units import UNITS  # noqa: E402

#: values a probe gives where the type alone does not make a valid one (a planar arm's
#: payload lies in the arm's plane)
HINTS = {
    "plant.payload.com": [1.2, 0.0, 0.0],
    "robot.urdf": "robot.urdf",
    "trajectory.points": lambda dims: [[1.0] * dims["n"]],
}

#: probes beyond what the search finds by itself: the forms of a key that no ``choice``
#: switches between (a filter by its transfer function, P_hat(0) as a multiple of P or as
#: zeros, a URDF robot)
EXTRA_PROBES: list[dict[str, Any]] = [
    {"controller.filter": {"num": [[1.0], [1.0]], "den": [[1.0, 5.0], [1.0, 5.0]]}},
    {"controller.filter": {"lambda": [5.0, 5.0]}},
    {"controller.initial_parameter_scale": 0.5},
    {"controller.initial_parameters": "zeros"},
    {"robot.urdf": "robot.urdf"},
]

#: the robot every probe runs on (its n and p stand for "one per joint" and "one per parameter")
PROBE_ROBOT = "two-link-paper"
#: a second robot, of other sizes: a default that differs on it depends on the robot
OTHER_ROBOT = "planar-3link"

#: at most this many probes (the search ends far below it)
MAX_PROBES = 400


@dataclasses.dataclass
class Key:
    """One key of the reference.

    Attributes
    ----------
    path : str
        Dotted path, e.g. ``controller.gamma``.
    kind : str
        What value it takes, from its check.
    default : str
        Its default as written in TOML ("required" for a key without one).
    where : str
        Where it applies ("always", or the schema's own words).
    unit, meaning : str
        From :data:`scenario_units.UNITS` ("" where missing).
    table : bool
        Whether it is a table of further keys.
    """

    path: str
    kind: str
    default: str
    where: str
    unit: str = ""
    meaning: str = ""
    table: bool = False


# --------------------------------------------------------------------------- the recording
class _Recorder:
    def __init__(self):
        self.takes: list[tuple[str, Callable, Any]] = []  # (path, check, default)
        self.only: dict[str, str] = {}  # path -> "with ..."
        self.sections: set[str] = set()


def _recording_section(base, rec: _Recorder):
    from adaptarm.fields import REQUIRED as base_required

    class Recording(base):
        def __init__(self, data, path):
            super().__init__(data, path)
            rec.sections.add(path)

        def take(self, name, check, default=base_required):
            rec.takes.append((self.key(name), check, default))
            return super().take(name, check, default)

        def only(self, names, where):
            for name in names:
                rec.only.setdefault(self.key(name), where)
            return super().only(names, where)

    return Recording


@contextlib.contextmanager
def _recording(rec: _Recorder):
    """Every module that walks a scenario table with Section uses the recording one."""
    import adaptarm.fields as fields
    from adaptarm.scenario import build, core, schema

    mods = [m for m in (schema, core, build) if getattr(m, "Section", None) is fields.Section]
    cls = _recording_section(fields.Section, rec)
    saved = [(m, m.Section) for m in mods]
    try:
        for m in mods:
            m.Section = cls
        yield
    finally:
        for m, s in saved:
            m.Section = s


# ------------------------------------------------------------------------- checks, by value
def _closure(check) -> dict[str, Any]:
    code = getattr(check, "__code__", None)
    if code is None or not check.__closure__:
        return {}
    return {n: c.cell_contents for n, c in zip(code.co_freevars, check.__closure__)}


def _unwrap(check):
    """The value check inside a wrapper that adds a bound (``_move_duration``)."""
    cl = _closure(check)
    inner = cl.get("check")
    return _unwrap(inner) if callable(inner) and inner is not check else check


def _family(check) -> str:
    return getattr(_unwrap(check), "__qualname__", "").split(".<locals>")[0]


def _size(n, dims) -> str:
    if n is None:
        return ""
    if n == dims["n"]:
        return "n"
    if n == dims["p"]:
        return "p"
    return f"{n}" if n in (1, 3, 6) else f"{n} (on {PROBE_ROBOT})"


def _sign(cl) -> str:
    return "positive " if cl.get("positive") else "non-negative " if cl.get("nonneg") else ""


def _describe(path: str, check, dims) -> str:
    """What a check accepts, from its kind and parameters; else from its own message for a
    value of the wrong type."""
    inner = _unwrap(check)
    fam = _family(check)
    cl = _closure(inner)
    if fam == "number":
        what = "whole number" if cl.get("integer") else "number"
        return f"{_sign(cl)}{what}"
    if fam == "vector":
        size = _size(cl.get("n"), dims)
        return f"{size + ' ' if size else ''}{_sign(cl)}numbers".replace("1 positive numbers",
                                                                          "1 positive number")
    if fam == "matrix_or_vector":
        size = _size(cl.get("n"), dims)
        return f"number, {size} numbers (diagonal) or {size} x {size} matrix"
    if fam == "nested_lists":
        return f"{_size(cl.get('n'), dims)} lists of numbers (one per joint)"
    if fam == "choice":
        return " | ".join(f'"{o}"' for o in cl["options"])
    if fam == "boolean":
        return "true | false"
    if fam == "string":
        return "string"
    if fam == "string_list":
        return "list of strings"
    doc = " ".join((getattr(inner, "__doc__", None) or "").split("\n\n")[0].split())
    if doc and "``" not in doc:
        return doc[0].lower() + doc[1:].rstrip(".")
    from adaptarm.errors import ScenarioError

    said = []
    for bad in ("?", object()):  # what the check says of a value it refuses
        try:
            check(path, bad)
        except ScenarioError as exc:
            msg = str(exc)
            msg = msg[len(path) + 2:] if msg.startswith(path + ": ") else msg
            msg = msg.split(", got ")[0]
            if msg.startswith("must be "):
                said.append(msg[len("must be "):].replace(f"{dims['n']} ", "n "))
        except Exception:  # noqa: BLE001 - a check that cannot describe itself
            pass
    return max(said, key=len) if said else "a table"


def _toml(v, dims) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        if v and all(not isinstance(x, (list, tuple, dict)) for x in v) and len(set(v)) == 1:
            per = {dims["n"]: "per joint", dims["p"]: "per parameter"}.get(len(v))
            if per:
                return f"{_toml(v[0], dims)} {per}"
        return "[" + ", ".join(_toml(x, dims) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x, dims)}" for k, x in v.items()) + " }"
    return str(v)


def _sample(path: str, check, dims):
    """A value that ``check`` accepts."""
    if path in HINTS:
        hint = HINTS[path]
        return hint(dims) if callable(hint) else copy.deepcopy(hint)
    fam = _family(check)
    cl = _closure(_unwrap(check))
    n = cl.get("n")
    if fam == "number":
        return 1 if cl.get("integer") else 1.0
    if fam in ("vector", "matrix_or_vector"):
        return [1.0] * (n if n is not None else 1)
    if fam == "nested_lists":
        return [[1.0]] * n
    if fam == "choice":
        return cl["options"][0]
    if fam == "boolean":
        return False
    if fam == "string":
        return "x"
    if fam == "string_list":
        return []
    return {}  # a table: its own required keys are filled in turn


# ------------------------------------------------------------------------------ the search
def _set(data: dict, path: str, value) -> None:
    parts = path.split(".")
    d = data
    for p in parts[:-1]:
        d = d.setdefault(p, {})
    d[parts[-1]] = value


def _probe(assign: dict[str, Any], dims,
           robot: str = PROBE_ROBOT) -> tuple[_Recorder, dict[str, Any]]:
    """Validate the scenario of ``assign`` (dotted path -> value), filling required keys until
    it passes or fails for another reason; the recorder holds what the validators took."""
    from adaptarm.errors import AdaptarmError
    from adaptarm.scenario import validate

    assign = dict(assign)
    for _ in range(60):
        data: dict[str, Any] = {"robot": {"model": robot}} if not any(
            k.startswith("robot.") for k in assign) else {}
        data.setdefault("trajectory", {})
        for k, v in assign.items():
            _set(data, k, copy.deepcopy(v))
        rec = _Recorder()
        try:
            with _recording(rec):
                validate(data)
            return rec, assign
        except AdaptarmError as exc:
            msg = str(exc)
            path = msg.split(": ")[0]
            if msg.endswith(": missing required key") and path not in assign:
                # a key read raw before its check (Section.raw) is a number or list: 1.0
                check = next((c for p, c, _ in reversed(rec.takes) if p == path), None)
                assign[path] = _sample(path, check, dims) if check else HINTS.get(path, 1.0)
                continue
            return rec, assign
    return rec, assign


def _probe_section(assign: dict[str, Any], dims, model) -> _Recorder:
    """``[plant]`` validated on a URDF-like model (its defaults differ: engine, torque limits),
    so that the reference needs no URDF robot installed."""
    from adaptarm.errors import AdaptarmError
    from adaptarm.scenario import schema

    rec = _Recorder()
    raw = {k.split(".", 1)[1]: v for k, v in assign.items() if k.startswith("plant.")}
    with contextlib.suppress(AdaptarmError), _recording(rec):
        schema._validate_plant(raw, model)
    return rec


class _URDFLike:
    """The probe robot as the plant section sees a URDF robot."""

    pin_model = None

    def __init__(self, model):
        self._model = model

    def __getattr__(self, name):
        return getattr(self._model, name)


@dataclasses.dataclass
class _Seen:
    check: Callable
    defaults: list = dataclasses.field(default_factory=list)  # (context, default)
    contexts: list = dataclasses.field(default_factory=list)  # the probes' assignments


#: the label of the probes of the plant on a URDF-like robot
URDF_CONTEXT = ("robot", "a URDF robot")


def _search(robot: str):
    """Every probe's takes on ``robot``: {path: _Seen}, the ``only`` texts, the tables."""
    from adaptarm.scenario import build_model

    model = build_model({"model": robot})
    dims = {"n": model.dof, "p": model.n_parameters}
    seen: dict[str, _Seen] = {}
    only: dict[str, str] = {}
    tables: set[str] = set()
    queue: list[dict[str, Any]] = [{}] + [dict(p) for p in EXTRA_PROBES]
    tried: set[tuple[str, str]] = set()
    base_assign: dict[str, Any] = {}
    done = 0

    def note(rec, given):
        only.update(rec.only)
        tables.update(s for s in rec.sections if "." in s)
        for path, check, default in rec.takes:
            s = seen.setdefault(path, _Seen(check))
            s.contexts.append(given)
            s.defaults.append((given, default))

    while queue and done < MAX_PROBES:
        want = queue.pop(0)
        with warnings.catch_warnings():  # a probe leaves keys out on purpose
            from adaptarm.errors import DefaultWarning

            warnings.simplefilter("ignore", DefaultWarning)
            rec, assign = _probe(want, dims, robot)
        if done == 0:
            base_assign = dict(assign)
        done += 1
        note(rec, dict(want))
        for path, check, default in rec.takes:
            fam = _family(check)
            options: list[Any] = []
            if fam == "choice":
                options = list(_closure(_unwrap(check))["options"])
            elif fam == "boolean" and default is False:
                options = [True]
            elif default is None and fam not in ("number", "vector", "matrix_or_vector",
                                                 "nested_lists", "string", "string_list"):
                options = [{}]  # an optional table, off by default: fill it
            for opt in options:
                sig = (path, repr(opt))
                if sig in tried or want.get(path, object()) == opt:
                    continue
                tried.add(sig)
                queue.append({**want, path: opt})
    # the plant as a URDF robot's (its engine and torque limits default otherwise)
    urdf = _URDFLike(model)
    plant = {k: v for k, v in base_assign.items() if k.startswith("plant.")}
    rec = _probe_section(plant, dims, urdf)
    for path, check, default in rec.takes:
        if path in seen:
            seen[path].defaults.append(({URDF_CONTEXT[0]: URDF_CONTEXT[1]}, default))
    return seen, only, tables, dims


def _context(c: dict) -> str:
    """A probe's choices in words: ``key = "option"`` for a choice or a flag, ``key given``
    for a value the probe only had to give (a table, a path)."""
    if c == {URDF_CONTEXT[0]: URDF_CONTEXT[1]}:
        return "URDF robots"
    probed = {k for p in EXTRA_PROBES for k in p}
    return " and ".join(f"{k} given" if k in HINTS or k in probed or isinstance(v, (dict, list))
                        else f"{k} = {_toml(v, {'n': -1, 'p': -1})}" for k, v in sorted(c.items()))


def _default(path: str, s: _Seen, dims, other: _Seen | None, other_dims) -> str:
    """The default as written in TOML: the base probe's, with the choices that change it."""
    from adaptarm.fields import REQUIRED

    def shown(d, dm):
        return "unset" if d is None else _toml(d, dm)

    given = [(c, d) for c, d in s.defaults if d is not REQUIRED]
    if not given:
        return "required"
    base = next((d for c, d in given if not _own(path, c)), given[0][1])
    text = shown(base, dims)
    if other is not None:
        o = [d for c, d in other.defaults if d is not REQUIRED and not _own(path, c)]
        if o and shown(o[0], other_dims) != text:
            text += f" on {PROBE_ROBOT} (depends on the robot)"
    alts = {}
    for c, d in given:
        c = _own(path, c)
        if c and shown(d, dims) != shown(base, dims):
            alts.setdefault(shown(d, dims), []).append(_context(c))
    for val, ctxs in alts.items():
        text += f"; {val} with " + " or ".join(dict.fromkeys(ctxs))
    return text


def _own(path: str, c: dict) -> dict:
    """A probe's choices less those of the key itself and of the tables it sits in."""
    return {k: v for k, v in c.items() if not (path == k or path.startswith(k + "."))}


def collect() -> list[Key]:
    """Every key the scenario schema accepts, in the order the validators take them.

    Returns
    -------
    list of Key
    """
    seen, only, tables, dims = _search(PROBE_ROBOT)
    seen2, _, _, dims2 = _search(OTHER_ROBOT)
    keys = []
    for path, s in seen.items():
        unit, meaning = UNITS.get(path, ("", ""))
        keys.append(Key(path=path, kind=_describe(path, s.check, dims),
                        default=_default(path, s, dims, seen2.get(path), dims2),
                        where=_where(path, s, only), unit=unit, meaning=meaning,
                        table=path in tables))
    return keys


def _where(path: str, s: _Seen, only: dict[str, str]) -> str:
    """Where a key applies: the schema's own words (:meth:`Section.only`), else the choices
    of the probes that took it, else "always"."""
    if path in only:
        return only[path].replace("'", '"')
    contexts = [_own(path, c) for c in s.contexts]
    if any(not c for c in contexts):
        return "always"
    common = set.intersection(*({(k, repr(v)) for k, v in c.items()} for c in contexts))
    if common:
        first = contexts[0]
        return "with " + " and ".join(_context({k: first[k]}) for k, _ in sorted(common))
    return "with " + " or ".join(dict.fromkeys(_context(c) for c in contexts))


# ---------------------------------------------------------------------------- the text
SECTION_TITLES = {
    "robot": "[robot]",
    "plant": "[plant]",
    "controller": "[controller]",
    "trajectory": "[trajectory]",
    "simulation": "[simulation]",
    "drift_monitor": "[drift_monitor]",
}


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def reference_rst(keys: list[Key] | None = None) -> str:
    """The reference as reStructuredText: one list table per section.

    Parameters
    ----------
    keys : list of Key, optional
        What :func:`collect` returned (collected anew when omitted).

    Returns
    -------
    str
    """
    keys = collect() if keys is None else keys
    out: list[str] = []
    for section, title in SECTION_TITLES.items():
        rows = [k for k in keys if k.path.split(".")[0] == section]
        if not rows:
            continue
        out += [title, "-" * len(title), "",
                ".. list-table::", "   :header-rows: 1", "   :widths: 17 18 12 8 15 30", "",
                "   * - key", "     - value", "     - default", "     - unit",
                "     - applies", "     - meaning"]
        for k in rows:
            name = k.path.split(".", 1)[1]
            kind = "table" if k.table else k.kind
            out += [f"   * - ``{name}``", f"     - {_cell(kind)}", f"     - {_cell(k.default)}",
                    f"     - {_cell(k.unit) or '—'}", f"     - {_cell(k.where)}",
                    f"     - {_cell(k.meaning)}"]
        out.append("")
    return "\n".join(out)


def missing_units(keys: list[Key]) -> list[str]:
    """Keys the schema accepts that :data:`UNITS` does not describe."""
    return [k.path for k in keys if k.path not in UNITS]


def stale_units(keys: list[Key]) -> list[str]:
    """Entries of :data:`UNITS` for keys the schema no longer accepts."""
    have = {k.path for k in keys}
    return [p for p in UNITS if p not in have]


if __name__ == "__main__":  # pragma: no cover - a look at the table
    ks = collect()
    for k in ks:
        print(f"{k.path:45s} {k.kind[:40]:40s} {k.default[:30]:30s} {k.where}")
    print(len(ks), "keys; without units:", missing_units(ks), "stale:", stale_units(ks))
