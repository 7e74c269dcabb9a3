"""The :class:`Scenario` and its loading: :func:`load_scenario` reads a TOML file or a dict,
:func:`validate` checks every section (:mod:`adaptarm.scenario.schema`) and fills every default,
so that the :class:`Scenario` it returns says exactly what will run.
"""

from __future__ import annotations

import copy
import difflib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .._frozen import freeze, to_plain
from .._recent import Recent
from ..errors import ScenarioError
from ..fields import _fmt, keyname, plain, read_toml
from .build import build_model
from .schema import (
    _check_output_memory,
    _cross_check,
    _plain_only,
    _remembering,
    _simulation_table,
    _validate_controller,
    _validate_drift_monitor,
    _validate_plant,
    _validate_robot,
    _validate_simulation,
    _validate_trajectory,
    output_samples,
)

SECTIONS = ("robot", "plant", "controller", "trajectory", "simulation", "drift_monitor")


# --------------------------------------------------------------------------------- the schema
@dataclass(frozen=True)
class Scenario:
    """A validated scenario: every section with all defaults filled in.

    Attributes
    ----------
    data : dict
        Normalised sections (plain Python types: suitable for TOML/JSON and for sweeps).
    source : str or None
        File it came from.
    """

    data: dict[str, Any]
    source: str | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.data[section]

    @property
    def dof(self) -> int:
        return self.model().dof

    def to_dict(self) -> dict[str, Any]:
        """A deep copy of the normalised sections."""
        return copy.deepcopy(self.data)

    def model(self):
        """The robot model (built once per scenario)."""
        if "model" not in self._cache:
            self._cache["model"] = build_model(self.data["robot"])
        return self._cache["model"]

    def frozen(self):
        """:attr:`data` as one read-only copy (:func:`adaptarm.simulation.result.freeze`),
        made once per scenario: what the Result of each of its runs records. Like
        :meth:`model`, it assumes :attr:`data` is not changed in place (a new value is a new
        scenario: :meth:`updated`)."""
        got = self._cache.get("frozen")
        if got is None:
            # the sections validated before (and frozen then) as they are: freeze() keeps
            # what it made
            parts = self._cache.get("frozen_parts", {})
            got = self._cache["frozen"] = freeze(
                {sec: parts[sec][0] if sec in parts else v for sec, v in self.data.items()}
            )
        return got

    def motion_key(self) -> str:
        """The desired motion by its specification (the ``[trajectory]`` section as sorted
        JSON), made once per scenario: the drift monitor caches the motion's excitation under
        it (like :meth:`frozen`, it assumes :attr:`data` is not changed in place)."""
        key = self._cache.get("motion_key")
        if key is None:
            part = self._cache.get("frozen_parts", {}).get("trajectory")
            derived = part[1] if part is not None else {}  # (shared with equal tables)
            key = derived.get("motion_key")
            if key is None:
                key = derived["motion_key"] = json.dumps(
                    self.data["trajectory"], sort_keys=True, default=str
                )
            self._cache["motion_key"] = key
        return key

    def __getstate__(self):
        # the controller built while validating is for this process's first build() only;
        # the frozen copy is made again where it is needed
        state = dict(self.__dict__)
        state["_cache"] = {
            k: v
            for k, v in self._cache.items()
            if k not in ("controller", "frozen", "frozen_parts")
        }
        return state

    def updated(self, values: Mapping[str, Any]) -> Scenario:
        """This scenario with some keys set anew, validated: exactly
        ``validate(merged, self.source)`` where ``merged`` is :attr:`data` with each value of
        ``values`` put at its dotted path (``{"controller.gamma": 2.0}``; missing tables on the
        path are created), and the same ScenarioError for a bad value.

        Only the sections the keys touch are copied and validated again, with those that depend
        on them (``[plant]`` -> ``[controller]``, then the checks across sections); the other
        sections are shared with this scenario (read them, do not change them), and so is the
        robot model unless a ``robot`` key is set (then everything is validated anew).
        """
        data = self.data
        touched: dict[str, Any] = {}
        for key, val in values.items():
            parts = key.split(".") if isinstance(key, str) else []
            sec = parts[0] if parts else None
            if (
                len(parts) < 2
                or sec == "robot"
                or sec not in SECTIONS
                or type(data.get(sec)) is not dict
            ):
                # a robot, a whole section or an unknown one: the whole scenario anew
                return validate(_merged(data, values), self.source)
            try:  # the rest of the data is plain already
                val = plain(val, key, len(parts))
            except ScenarioError:  # the message validate() gives (the first bad value in order)
                return validate(_merged(data, values), self.source)
            touched[sec] = _with_path(touched.get(sec, data[sec]), parts[1:], val, key)
        if not touched:
            return self
        new = dict(data)
        new.update(touched)
        model = self.model()
        built: dict[str, Any] = {}
        if "plant" in touched:
            new["plant"] = _validate_plant(new["plant"], model)
        if "plant" in touched or "controller" in touched:
            new["controller"] = _validate_controller(
                new["controller"], model, new["plant"], built=built
            )
        for sec, fn in (
            ("trajectory", _validate_trajectory),
            ("simulation", _validate_simulation),
            ("drift_monitor", _validate_drift_monitor),
        ):
            if sec in touched:
                new[sec] = fn(new[sec], model)
        out = {sec: new[sec] for sec in SECTIONS}
        _cross_check(out)
        built.pop("defaults_said", None)  # said when the scenario was first read
        scn = Scenario(out, self.source)
        scn._cache["model"] = model
        scn._cache.update(built)
        # the sections shared with this scenario share their read-only copies too
        mine: dict[str, Any] = self._cache.get("frozen_parts", {})
        whole: Mapping[str, Any] = self._cache.get("frozen") or {}
        shared: dict[str, Any] = {
            sec: mine[sec] if sec in mine else (whole[sec], {})
            for sec in SECTIONS
            if out[sec] is data[sec] and (sec in mine or sec in whole)
        }
        if shared:
            scn._cache["frozen_parts"] = shared
        return scn


def _with_path(d: Mapping[str, Any], parts: list[str], value, key: str) -> dict[str, Any]:
    """A copy of table ``d`` with ``value`` at path ``parts`` (tables on the path copied,
    missing ones created); ``key`` names the whole path in the error for a non-table."""
    out = dict(d)
    if len(parts) == 1:
        out[parts[0]] = value
        return out
    sub = out.get(parts[0], {})
    if not isinstance(sub, Mapping):
        raise ScenarioError(f"{key}: {keyname(parts[0])} is not a table, got {_fmt(sub)}")
    out[parts[0]] = _with_path(sub, parts[1:], value, key)
    return out


def _merged(data: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` with each value of ``values`` at its dotted path (see :meth:`Scenario.updated`)."""
    out = dict(data)
    for key, val in values.items():
        if not isinstance(key, str) or not key:
            raise ScenarioError(
                f"scenario update: keys must be dotted paths such as "
                f"'controller.gamma', got {_fmt(key)}"
            )
        out = _with_path(out, key.split("."), val, key)
    return out


def _law_classes_named(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """A scenario given in Python may name its law by the class (``controller.law =
    MyLaw``, a subclass of :class:`adaptarm.control.Law`): that becomes the class's origin
    (:func:`adaptarm.control.law.law_origin`), the name a scenario file would give."""
    ctrl = data.get("controller")
    law = ctrl.get("law") if isinstance(ctrl, Mapping) else None
    if not isinstance(law, type):
        return data
    assert isinstance(ctrl, Mapping)  # law came from it
    from ..control.law import Law, law_origin

    if not issubclass(law, Law):
        raise ScenarioError(
            f"controller.law: {law.__qualname__} is not a subclass of adaptarm.control.Law"
        )
    if law.builtin:
        raise ScenarioError(
            f"controller.law: {law.__qualname__} is a built-in law: name it {law.name!r}"
        )
    return {**data, "controller": {**ctrl, "law": law_origin(law)}}


#: the sections :func:`validate` checked last, by (section, the exact text of the table given,
#: the model it was checked against) -> (the validated table, the model, (its read-only copy,
#: what is derived from it))): a caller that validates many scenarios differing in a few keys
#: (an optimiser's loop, ``adaptarm.simulate`` of a new dict each call) checks each unchanged
#: table once. Only ``[robot]`` naming a built-in robot, ``[plant]``, ``[trajectory]``,
#: ``[drift_monitor]`` and the table checks of ``[simulation]``, which read nothing but the
#: table and the model (not a URDF file, a law file, the memory free now or a built
#: controller); each scenario gets its own copy of the validated table
_SEEN = Recent(24)


def _seen(section: str, check, raw, model, parts: dict | None = None) -> dict:
    """``check(raw, model)``, the validated table, remembered (:data:`_SEEN`) where the table
    holds only plain values; ``parts[section]`` then receives (its read-only copy, a dict of
    what is derived from it), kept with it: what :meth:`Scenario.frozen` and
    :meth:`Scenario.motion_key` of every scenario with this table share."""
    if not _plain_only(raw) or not _remembering():
        return check(raw, model)
    key = (section, repr(raw), id(model))
    hit = _SEEN.get(key)
    if hit is None or hit[1] is not model:
        out = check(raw, model)
        hit = (out, model, (freeze(out), {}))
        _SEEN.put(key, hit)
    if parts is not None:
        parts[section] = hit[2]
    return to_plain(hit[0])


def _simulation_seen(raw, model, parts: dict) -> dict:
    """``_validate_simulation(raw, model)``: its table's checks remembered as in :func:`_seen`,
    then, for each scenario, whether the run's output fits in the memory free now."""
    out = _seen("simulation", _simulation_table, raw, model, parts)
    _check_output_memory(output_samples(out), model)
    return out


def _robot_seen(raw, base_dir: str | None, parts: dict | None = None) -> tuple[dict, Any]:
    """``_validate_robot(raw, base_dir)``: (the table, the model), remembered (:data:`_SEEN`)
    for a built-in robot while its name stands for the same factory (a URDF file is read
    again each time); ``parts["robot"]`` as in :func:`_seen`."""
    from ..models import _REGISTRY

    if (
        raw is not None
        and (type(raw) is not dict or "urdf" in raw or not _plain_only(raw))
        or not _remembering()
    ):
        return _validate_robot(raw, base_dir)
    name = (raw or {}).get("model", "two-link-paper")
    factory = _REGISTRY.get(name, (None,))[0] if isinstance(name, str) else None
    key = ("robot", repr(raw), id(factory))
    hit = _SEEN.get(key)
    if hit is not None and factory is not None and hit[1][0] is factory:
        out, (_, model), part = hit
    else:
        out, model = _validate_robot(raw, base_dir)
        if factory is None:
            return to_plain(out), model
        part = (freeze(out), {})
        _SEEN.put(key, (out, (factory, model), part))
    if parts is not None:
        parts["robot"] = part
    return to_plain(out), model


def validate(data: Mapping[str, Any], source: str | None = None) -> Scenario:
    """Validate a scenario mapping; raise :class:`ScenarioError` with a one-line message.

    A ``[robot]`` table naming a built-in robot, a ``[plant]`` or a ``[trajectory]`` table
    equal to one of the last validated is not checked again (its validated table is copied);
    scenarios with the same built-in ``[robot]`` table then share its robot model, as
    :meth:`Scenario.updated` shares it."""
    if not isinstance(data, Mapping):
        raise ScenarioError(f"scenario must be a table of sections, got {_fmt(data)}")
    data = _law_classes_named(data)
    data = plain(data)
    for key in data:
        if key not in SECTIONS:
            hint = difflib.get_close_matches(str(key), SECTIONS, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ScenarioError(f"{keyname(key)}: unknown section{extra}")
    base_dir = os.path.dirname(os.path.abspath(source)) if source else None
    parts: dict[str, Any] = {}  # the read-only copies of the tables validated before
    robot, model = _robot_seen(data.get("robot"), base_dir, parts)
    plant = _seen("plant", _validate_plant, data.get("plant"), model, parts)
    built: dict[str, Any] = {}
    out = {
        "robot": robot,
        "plant": plant,
        "controller": _validate_controller(
            data.get("controller"), model, plant, built=built, base_dir=base_dir
        ),
        "trajectory": _seen(
            "trajectory", _validate_trajectory, data.get("trajectory"), model, parts
        ),
        "simulation": _simulation_seen(data.get("simulation"), model, parts),
        "drift_monitor": _seen(
            "drift_monitor", _validate_drift_monitor, data.get("drift_monitor"), model, parts
        ),
    }
    _cross_check(out)
    said = built.pop("defaults_said", None)
    if said:  # the user's file left out a key whose default changes the law: say so once
        import warnings

        from ..errors import DefaultWarning

        warnings.warn(said, DefaultWarning, stacklevel=3)
    scn = Scenario(out, source)
    scn._cache["model"] = model
    scn._cache.update(built)
    if parts:
        scn._cache["frozen_parts"] = parts
    return scn


def load_scenario(path_or_dict) -> Scenario:
    """Load and validate a scenario from a TOML path or a dict (or return a Scenario as is).

    Raises
    ------
    ScenarioError
        With a one-line message naming the key at fault.
    """
    if isinstance(path_or_dict, Scenario):
        return path_or_dict
    if isinstance(path_or_dict, Mapping):
        return validate(path_or_dict)
    if isinstance(path_or_dict, (str, os.PathLike)):
        return validate(read_toml(path_or_dict, "scenario file"), source=os.fspath(path_or_dict))
    raise ScenarioError(f"scenario must be a path or a dict, got {type(path_or_dict).__name__}")
