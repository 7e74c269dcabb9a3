"""The scenario schema: one validator per section (``[robot]``, ``[plant]``, ``[controller]``,
``[trajectory]``, ``[simulation]``, ``[drift_monitor]``) and the checks across sections.

Each validator takes the raw table and returns it normalised (plain Python types, every default
filled in), or raises :class:`~adaptarm.errors.ScenarioError` with a one-line message that names
the key at fault. Where a value is only checkable by building its object (the robot model, a
filter, the controller), the validator builds it with :mod:`adaptarm.scenario.build`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .. import fields as _fields
from .._frozen import freeze, to_plain
from .._recent import Recent
from ..errors import ModelError, ScenarioError
from ..fields import (
    _SCALARS,
    Section,
    _fmt,
    boolean,
    choice,
    matrix_or_vector,
    nested_lists,
    number,
    plain,
    string,
    string_list,
    vector,
)
from .build import (
    _sensor_in_use,
    build_controller,
    build_filter,
    build_model,
    build_payload,
    friction_model,
)


def _locked_joints(path, v):
    """A list of joint names (locked at neutral), or a table name = position (a continuous
    joint's angle), rad or m."""
    if isinstance(v, Mapping):
        return {string(path, k): number()(f"{path}.{k}", x) for k, x in v.items()}
    return string_list(path, v)


def _validate_robot(raw, base_dir: str | None = None) -> tuple[dict, Any]:
    """``model = "<built-in>"`` or ``urdf = "<path>"`` (relative to the scenario file), with
    ``locked_joints``, ``base_parameters`` and ``balance_inertia`` for URDFs."""
    sec = Section(raw, "robot")
    if sec.has("model") and sec.has("urdf"):
        raise ScenarioError("robot.urdf: give either robot.model or robot.urdf, not both")
    if sec.has("urdf"):
        path = sec.take("urdf", string)
        if not os.path.isabs(path):
            path = os.path.join(base_dir or os.getcwd(), path)
        sec.out["urdf"] = os.path.normpath(path)
        sec.take("locked_joints", _locked_joints, default=[])
        sec.take("base_parameters", boolean, default=True)
        sec.take("balance_inertia", boolean, default=False)
        key = "urdf"
    else:
        sec.take("model", string, default="two-link-paper")
        for name in ("locked_joints", "base_parameters", "balance_inertia"):
            if sec.has(name):
                raise sec.error(name, "only allowed with robot.urdf")
        key = "model"
    out = sec.finish()
    try:
        model = build_model(out)
    except ModelError as exc:
        if key == "urdf" and "locked joint" in str(exc):
            key = "locked_joints"
        raise ScenarioError(f"robot.{key}: {exc}") from None
    return out, model


ENGINES = ("analytic", "pinocchio", "mujoco")


def _is_urdf(model) -> bool:
    return hasattr(model, "pin_model")


def _validate_plant(raw, model) -> dict:
    n = model.dof
    sec = Section(raw, "plant")
    sec.take("input_scaling", vector(n, positive=True), default=[1.0] * n)
    sec.take("initial_q", vector(n), default=None)
    sec.take("initial_qd", vector(n), default=None)
    engine = sec.take(
        "engine", choice(*ENGINES), default="pinocchio" if _is_urdf(model) else "analytic"
    )
    if engine == "analytic" and _is_urdf(model):
        raise sec.error("engine", "'analytic' is for analytic models; use 'pinocchio' or 'mujoco'")
    if engine == "pinocchio" and not _is_urdf(model):
        raise sec.error("engine", f"'pinocchio' needs a URDF robot, {model.name!r} is analytic")
    if engine == "mujoco" and not _is_urdf(model) and getattr(model, "physical", None) is None:
        raise sec.error(
            "engine", f"'mujoco' needs a URDF robot or physical link data ({model.name!r})"
        )
    for name in ("viscous", "coulomb", "armature"):
        sec.take(name, vector(n, nonneg=True), default=[0.0] * n)
    sec.take("coulomb_smoothing", number(positive=True), default=0.05)
    _validate_faults(sec, n)
    sec.take("payload", lambda path, v: _validate_payload(path, v, model), default=None)
    return sec.finish()


def _payload_inertia(path, v):
    """A 3x3 matrix (nested lists) or 6 numbers [ixx, ixy, ixz, iyy, iyz, izz]."""
    v = plain(v, path)
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
        if len(v) != 3:
            raise ScenarioError(f"{path}: must be 3x3, got {len(v)} rows")
        return [vector(3)(f"{path}[{i}]", row) for i, row in enumerate(v)]
    if isinstance(v, (list, tuple)) and len(v) != 6:
        raise ScenarioError(
            f"{path}: must be a 3x3 matrix or 6 numbers [ixx, ixy, ixz, iyy, "
            f"iyz, izz], got {len(v)} numbers"
        )
    return vector(6)(path, v)


def _validate_payload(path: str, v, model) -> dict:
    """``payload = { at, mass, com, inertia }``: a rigid payload on the last link
    (:class:`adaptarm.models.payload.Payload`), checked against the model that carries it."""
    from ..models.payload import payload_parameters

    s = Section(v, path)
    s.take("at", number(nonneg=True))
    s.take("mass", number(positive=True))
    s.take("com", vector(3))
    s.take("inertia", _payload_inertia, default=None)
    out = s.finish()
    try:
        payload_parameters(model, build_payload(out))
    except ModelError as exc:
        msg = str(exc)
        if msg.startswith("payload "):  # "payload <key>: ..." names the key at fault
            raise ScenarioError(f"{path}.{msg[len('payload ') :]}") from None
        raise ScenarioError(f"{path}: {msg}") from None
    return out


#: [plant] keys that model the sensor (they act once per sample: sampled mode only)
SENSOR_KEYS = ("noise", "encoder_counts", "velocity", "delay_samples")


def _validate_faults(sec: Section, n: int) -> None:
    """The fault keys of ``[plant]`` (plants/faults.py), each off by default."""

    def noise(path, v):
        s = Section(v, path)
        s.take("position", number(nonneg=True), default=0.0)
        s.take("velocity", number(nonneg=True), default=0.0)
        s.take("seed", number(nonneg=True, integer=True), default=0)
        return s.finish()

    def disturbance(path, v):
        s = Section(v, path)
        kind = s.take("kind", choice("sine", "constant"))
        s.take("amplitude", vector(n))
        if kind == "sine":
            s.take("frequency", number(positive=True))
        else:
            s.only(("frequency",), "with kind = 'sine'")
        return s.finish()

    def scaling_change(path, v):
        s = Section(v, path)
        kind = s.take("kind", choice("step", "ramp"))
        s.take("at", number(nonneg=True))
        s.take("to", vector(n, positive=True))
        if kind == "ramp":
            s.take("duration", number(positive=True))
        else:
            s.only(("duration",), "with kind = 'ramp'")
        return s.finish()

    sec.take("noise", noise, default=None)
    sec.take("encoder_counts", number(positive=True, integer=True), default=None)
    vel = sec.take("velocity", choice("measured", "differentiated"), default="measured")
    sec.take("delay_samples", number(nonneg=True, integer=True), default=0)

    def torque_limit(path, v):
        if isinstance(v, str):
            if v != "none":
                raise ScenarioError(
                    f"{path}: must be {n} positive numbers or 'none', got {_fmt(v)}"
                )
            return v
        return vector(n, positive=True)(path, v)

    # absent: the robot's own limits (torque_limit_of); "none": no saturation
    sec.take("torque_limit", torque_limit, default=None)
    sec.take("disturbance", disturbance, default=None)
    sec.take("input_scaling_change", scaling_change, default=None)
    nz = sec.out["noise"]
    if vel == "differentiated" and nz is not None and nz["velocity"] > 0:
        raise ScenarioError(
            "plant.noise.velocity: unused with plant.velocity = 'differentiated' (the velocity "
            "comes from the quantised position); set it to 0 or remove it"
        )


#: the filter tables validated last: (n, the table's repr) -> (the table, its ErrorFilter; each
#: controller gets a copy of it)
_FILTERS = Recent(16)


def _plain_only(v) -> bool:
    """Whether ``v`` holds only dicts, lists and the scalars whose text says all of them (what
    a table's ``repr`` can stand for exactly)."""
    t = type(v)
    if t in _SCALARS:
        return True
    if t is dict:
        for k, x in v.items():
            if type(k) is not str or (type(x) not in _SCALARS and not _plain_only(x)):
                return False
        return True
    if t is list:
        for x in v:
            if type(x) not in _SCALARS and not _plain_only(x):
                return False
        return True
    return False


def _remembering() -> bool:
    """Whether the validators read tables with adaptarm's own ``Section`` (a tool that records
    what they take, as the documentation's key reference does, puts its own in place: then
    every table is checked, each time)."""
    return Section is _fields.Section


def _validate_filter(path: str, v, n: int, built: dict | None = None) -> dict:
    """A filter table, checked by building the filter (given to ``built["filter"]``); a table
    equal to one of the last validated is not checked or built again."""
    key = None
    if type(v) is dict and _plain_only(v) and _remembering():
        key = (n, repr(v))
        hit = _FILTERS.get(key)
        if hit is not None:
            if built is not None:
                built["filter"] = hit[1].copy()
            return to_plain(hit[0])
    out = _checked_filter(path, v, n, built)
    if key is not None and built is not None:
        _FILTERS.put(key, (freeze(out), built["filter"].copy()))
    return out


def _checked_filter(path: str, v, n: int, built: dict | None) -> dict:
    """:func:`_validate_filter` of a table not seen before."""
    sec = Section(v, path)
    if sec.has("lambda") and (sec.has("num") or sec.has("den")):
        raise ScenarioError(f"{path}: give either lambda or num/den, not both")
    if sec.has("num") or sec.has("den"):
        sec.take("num", nested_lists(n))
        sec.take("den", nested_lists(n))
    else:
        lam = sec.raw("lambda", 5.0)
        if isinstance(lam, (list, tuple)):
            sec.take("lambda", vector(n, positive=True))
        else:
            sec.take("lambda", number(positive=True), default=5.0)
    out = sec.finish()
    try:
        filt = build_filter(out, n)
    except ModelError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    if built is not None:
        built["filter"] = filt
    return out


def _validate_controller(
    raw,
    model,
    plant: Mapping[str, Any] | None = None,
    *,
    built: dict | None = None,
    base_dir: str | None = None,
) -> dict:
    """``[controller]``, checked by building the controller; ``built`` (a dict) receives
    ``"controller"``: (its model, the controller) where :func:`build` may use that one (no
    anti-windup, so the plant's torque limit does not enter it). ``base_dir``: the folder a
    law file's path is relative to (the scenario's)."""
    sec = Section(raw, "controller")
    if sec.take("friction", boolean, default=False):
        if plant is None:
            raise sec.error("friction", "needs the [plant] section's friction values")
        model = friction_model(model, plant)
    n, p = model.dof, model.n_parameters
    from ..control.catalogue import CATALOGUE, LAW_KEYS, LAW_WHERE, LAWS

    law_raw = sec.raw("law", "adaptive")
    if isinstance(law_raw, str) and ":" in law_raw:
        return _validate_own_law(sec, law_raw, model, n, p, built, base_dir)
    law = sec.take("law", _law_name(LAWS), default="adaptive")
    entry = CATALOGUE[law]
    keys = entry.keys
    said = _defaults_said(sec, keys)
    if said and built is not None:
        built["defaults_said"] = said
    for key in LAW_KEYS:
        if key not in keys:
            sec.only((key,), LAW_WHERE[key])
            if key == "initial_parameters":
                sec.only(("initial_parameter_scale",), LAW_WHERE[key])
    if "input_scaling_estimate" in keys:  # not in a law that assumes A = I
        sec.take("input_scaling_estimate", vector(n, positive=True), default=[1.0] * n)
    filt: dict[str, Any] = {}  # the filter built while checking the table
    sec.take("filter", lambda path, v: _validate_filter(path, v, n, filt), default={"lambda": 5.0})
    if "Kp" in keys:
        sec.take("Kp", matrix_or_vector(n))
        sec.take("Kv", matrix_or_vector(n))
        sec.take("model_parameters", vector(p), default=None)
    if "K" in keys:
        sec.take("K", matrix_or_vector(n))
    if "Ki" in keys:
        sec.take("Ki", matrix_or_vector(n), default=0.0)
    if "gamma" in keys and entry.ordinary:  # Gamma acts on the ordinary parameters
        from ..control.laws import ordinary_parameter_map

        try:
            po = ordinary_parameter_map(model)[0].shape[1]
        except ModelError as exc:
            raise sec.error("law", str(exc)) from None
        sec.take("gamma", matrix_or_vector(po), default=1.0)
    elif "gamma" in keys:
        sec.take("gamma", matrix_or_vector(p), default=1.0)
    if "initial_parameters" in keys:
        # ordinary: theta_hat(0), or a row-decoupled P_hat(0) (its classes check)
        _take_initial_parameters(sec, None if entry.ordinary else p, p)
    if "robust" in keys:
        sec.take("robust", lambda path, v: _validate_robust(path, v, law, n, p), default=None)
    if "anti_windup" in keys:
        sec.take("anti_windup", choice("none", "conditional"), default="none")
    if "least_squares" in keys:
        sec.take("least_squares", boolean, default=True)
    if "prediction_filter" in keys:
        sec.take("prediction_filter", number(positive=True), default=10.0)
    if "prediction_gain" in keys:
        sec.take("prediction_gain", number(positive=True), default=1.0)
    if "stack_size" in keys:
        from ..control.laws import MAX_STACK_SIZE, default_stack_size

        size = sec.take(
            "stack_size", number(positive=True, integer=True), default=default_stack_size(model)
        )
        if size > MAX_STACK_SIZE:
            m = max(b.stop - b.start for b in model.blocks)
            raise sec.error(
                "stack_size",
                f"must be at most {MAX_STACK_SIZE} slots per row "
                f"(full rank needs the largest row block, {m}), got {size:g}",
            )
    if "record_tol" in keys:
        sec.take("record_tol", number(positive=True), default=0.05)
    Ki = sec.out.get("Ki", 0.0)
    if (
        sec.out.get("anti_windup", "none") != "none"
        and isinstance(Ki, list)
        and isinstance(Ki[0], list)
    ):
        if any(Ki[i][j] != 0 for i in range(n) for j in range(n) if i != j):
            raise ScenarioError("controller.anti_windup: 'conditional' needs a diagonal Ki")
    rob = sec.out.get("robust")
    if (
        rob is not None
        and rob["kind"] == "projection"
        and isinstance(sec.out["initial_parameters"], list)
    ):
        bounds = zip(sec.out["initial_parameters"], rob["lower"], rob["upper"], strict=True)
        for j, (v, lo, hi) in enumerate(bounds):
            if not lo <= v <= hi:
                raise ScenarioError(
                    f"controller.initial_parameters[{j}]: must lie in the projection box of "
                    f"controller.robust ([{lo}, {hi}]), got {v}"
                )
    out = sec.finish()
    try:
        controller = build_controller(out, model, torque_limit=[1.0] * n, filter=filt.get("filter"))
    except ModelError as exc:
        raise ScenarioError(_controller_message(str(exc))) from None
    if built is not None and out.get("anti_windup", "none") == "none":
        built["controller"] = (model, controller)
    return out


#: keys whose default changes what a law does, and what the default is
DEFAULTS_SAID = {
    "Ki": "Ki = 0 (no integral action)",
    "gamma": "gamma = 1 (Gamma = I)",
    "initial_parameters": "initial_parameters = 0 (P_hat(0) = 0)",
}


def _defaults_said(sec: Section, keys) -> str | None:
    """The line that names the keys a law takes that the table leaves out and whose default
    changes the law (:data:`DEFAULTS_SAID`), or None; :func:`adaptarm.scenario.validate`
    says it (a :class:`~adaptarm.errors.DefaultWarning`) once the whole scenario is valid. A
    validated scenario has every key, so it never says it again."""
    left = [
        said
        for key, said in DEFAULTS_SAID.items()
        if key in keys
        and not sec.has(key)
        and not (key == "initial_parameters" and sec.has("initial_parameter_scale"))
    ]
    return f"controller: not given, so by default {'; '.join(left)}" if left else None


def _law_name(laws) -> Callable:
    """Check: a built-in law's name (the message also says how to name a law file)."""
    check = choice(*laws)

    def run(path, v):
        try:
            return check(path, v)
        except ScenarioError as exc:
            raise ScenarioError(
                f"{exc}; or a law of your own: 'file.py:Class' or 'package.module:Class'"
            ) from None

    return run


def _take_initial_parameters(sec: Section, size: int | None, p: int) -> None:
    """``initial_parameters`` (a vector of ``size`` entries, any length for None, or
    ``"zeros"``) or ``initial_parameter_scale`` (P_hat(0) = scale * P, the true row-decoupled P),
    not both; without either, P_hat(0) = 0 (p entries; None where ``size`` is None)."""
    P_hat0 = sec.raw("initial_parameters", None)
    scale = sec.raw("initial_parameter_scale", None)
    if P_hat0 is not None and scale is not None:
        raise sec.error("initial_parameter_scale", "give either it or initial_parameters, not both")
    if scale is not None:
        sec.take("initial_parameter_scale", number())
        sec.take("initial_parameters", vector(size), default=None)
    else:
        sec.take("initial_parameter_scale", number(), default=None)
        if isinstance(P_hat0, str):
            sec.take("initial_parameters", choice("zeros"))
        else:
            sec.take(
                "initial_parameters", vector(size), default=None if size is None else [0.0] * p
            )


def _validate_own_law(
    sec: Section, spec: str, model, n: int, p: int, built: dict | None, base_dir: str | None
) -> dict:
    """``[controller] law = "file.py:Class"`` or ``"package.module:Class"``: a law of the
    :class:`adaptarm.control.Law` interface, whose keys (:attr:`~adaptarm.control.Law.keys`)
    are checked here as the built-in keys are, and whose function is compiled once (a broken
    file is one line naming it)."""
    from ..control.law import REQUIRED, compile_check, law_class, resolve_law

    origin = resolve_law(spec, base_dir)
    cls = law_class(origin)
    sec.take("law", lambda path, v: origin)
    sec.take("input_scaling_estimate", vector(n, positive=True), default=[1.0] * n)
    filt: dict[str, Any] = {}
    sec.take("filter", lambda path, v: _validate_filter(path, v, n, filt), default={"lambda": 5.0})
    _take_initial_parameters(sec, p, p)
    for name, key in cls.keys.items():

        def check(path: str, v: Any, key: Any = key) -> Any:
            return key.check(path, v, n, p)

        sec.take(name, check, default=key.default if key.default is not REQUIRED else REQUIRED)
    out = sec.finish()
    try:
        controller = build_controller(out, model, filter=filt.get("filter"))
        compile_check(controller)
    except ModelError as exc:
        raise ScenarioError(_controller_message(str(exc))) from None
    if built is not None:
        built["controller"] = (model, controller)
    return out


def _controller_message(msg: str) -> str:
    """'K must be ...' -> 'controller.K: must be ...' (the key path first, as elsewhere)."""
    from ..control.catalogue import GAIN_KEYS

    for label, key in GAIN_KEYS.items():
        if msg.startswith(label + " "):
            return f"{key}: {msg[len(label) + 1 :]}"
    return f"controller: {msg}"


def _validate_robust(path: str, v, law: str, n: int, p: int) -> dict:
    """``[controller] robust = { kind = ..., ... }`` (control/robust.py)."""
    from ..control.catalogue import CATALOGUE, GRADIENT_LAWS, ROBUST_KINDS

    if law not in GRADIENT_LAWS:
        raise ScenarioError(
            f"{path}: only for a gradient law ({', '.join(GRADIENT_LAWS)}), got law = {law!r}"
        )
    sec = Section(v, path)
    kind = sec.take("kind", choice(*ROBUST_KINDS))
    if kind == "projection" and CATALOGUE[law].ordinary:
        raise sec.error(
            "kind",
            "projection acts on the row-decoupled copies: not for law "
            f"{law!r} (use sigma, e-mod or deadzone)",
        )
    for key, owner in (
        ("sigma", "sigma"),
        ("nu", "e-mod"),
        ("width", "deadzone"),
        ("lower", "projection"),
        ("upper", "projection"),
    ):
        if owner != kind:
            sec.only((key,), f"with kind = {owner!r}")
    if kind in ("sigma", "e-mod"):
        sec.take(ROBUST_KINDS[kind] or kind, number(positive=True))  # sigma, nu: never None
    elif kind == "deadzone":
        w = sec.raw("width")
        sec.take(
            "width",
            vector(n, positive=True) if isinstance(w, (list, tuple)) else number(positive=True),
        )
    else:
        lo = sec.take("lower", vector(p))
        hi = sec.take("upper", vector(p))
        for j, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if not a < b:
                raise ScenarioError(f"{path}.upper[{j}]: must exceed lower[{j}] ({a}), got {b}")
    out = sec.finish()
    try:
        from ..control.robust import make_robust

        make_robust(out, n)
    except ModelError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return out


def _move_duration(check: Callable) -> Callable:
    """``check``, then every value at least the shortest move, ``MIN_DURATION`` s."""
    from ..trajectories import MIN_DURATION

    def bounded(path, v):
        v = check(path, v)
        for i, x in enumerate(v if isinstance(v, list) else [v]):
            if x < MIN_DURATION:
                where = f"{path}[{i}]" if isinstance(v, list) else path
                raise ScenarioError(f"{where}: must be at least {MIN_DURATION:g} s, got {x}")
        return v

    return bounded


def _validate_trajectory(raw, model) -> dict:
    n = model.dof
    sec = Section(raw, "trajectory")
    kind = sec.take("kind", choice("cubic", "waypoints", "sines"), default="cubic")
    # keys of the other kinds: refused saying which kind they belong to
    if kind != "cubic":
        sec.only(("qf", "tf"), "with kind = 'cubic'")
    if kind != "waypoints":
        sec.only(("points", "durations", "dwell"), "with kind = 'waypoints'")
    if kind != "sines":
        sec.only(("offset", "amplitude", "frequency"), "with kind = 'sines'")
    if kind == "cubic":
        sec.take("q0", vector(n), default=[0.0] * n)
        sec.take("qf", vector(n))
        sec.take("tf", _move_duration(number(positive=True)))
    elif kind == "waypoints":
        sec.take("q0", vector(n), default=[0.0] * n)
        pts = sec.take("points", _waypoint_list(n))
        durations = sec.take("durations", _move_duration(vector(positive=True)))
        if len(durations) != len(pts):
            raise sec.error(
                "durations", f"must have one entry per point ({len(pts)}), got {len(durations)}"
            )
        sec.take("dwell", number(nonneg=True), default=0.0)
    else:
        sec.only(("q0",), "with kind = 'cubic' or 'waypoints'")
        sec.take("offset", vector(n), default=[0.0] * n)
        amp = sec.take("amplitude", nested_lists(n))
        freq = sec.take("frequency", nested_lists(n))
        for i, (a, f) in enumerate(zip(amp, freq, strict=True)):
            if len(a) != len(f):
                raise ScenarioError(
                    f"trajectory.frequency[{i}]: must have as many harmonics as amplitude[{i}] "
                    f"({len(a)}), got {len(f)}"
                )
            if any(x < 0 for x in f):
                raise ScenarioError(f"trajectory.frequency[{i}]: frequencies must not be negative")
    return sec.finish()


def _waypoint_list(n: int) -> Callable:
    """A non-empty list of joint vectors of n entries each."""

    def check(path, v):
        if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (list, tuple)) or not v:
            raise ScenarioError(f"{path}: must be a non-empty list of joint vectors, got {_fmt(v)}")
        return [vector(n)(f"{path}[{i}]", x) for i, x in enumerate(v)]

    return check


METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


#: limits that keep a mistyped number from running for days
MAX_SAMPLES = 1e8


MAX_SUBSTEPS = 1000


#: plant RK4 steps of a sampled run: samples (duration x rate_hz) x substeps
MAX_PLANT_STEPS = 1e9


MAX_OUTPUT_SAMPLES = 5e7


MAX_DURATION = 1e6


DEFAULT_MAX_EVALUATIONS = 5_000_000


DEFAULT_MAX_WALL_S = 3600.0


#: the smallest rtol solve_ivp uses (it raises a smaller one to this silently)
MIN_RTOL = 100 * np.finfo(float).eps


#: share of the available memory a run's output may take
MEMORY_FRACTION = 0.5


CONTINUOUS_KEYS = ("method", "rtol", "atol", "max_evaluations")


SAMPLED_KEYS = ("rate_hz", "substeps", "engine")


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` of /proc/meminfo, else
    the free pages), or None where neither is known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def output_bytes(n_out: int, n: int, p: int) -> int:
    """Estimated peak bytes of a run's output: ``n_out`` samples of the Result's signals
    (t, q, qd, q_d, qd_d, qdd_d, e, r, tau, z, V, P_hat: 9 n + p + 2 columns) plus the state
    history twice (the solver's and the engine's copy, about 4 n + p columns each), 8 bytes a
    number."""
    return int(n_out) * (17 * n + 3 * p + 2) * 8


#: an output smaller than this is not checked against the available memory (a machine
#: without twice as much free fails anyway; the check reads /proc/meminfo, a cost per run)
SMALL_OUTPUT_BYTES = 64 * 2**20


def _check_output_memory(n_out: float, model) -> None:
    # available_memory as adaptarm.scenario holds it, where a caller may put its own
    from . import available_memory

    need = output_bytes(int(n_out), model.dof, model.n_parameters)
    if need < SMALL_OUTPUT_BYTES:
        return
    avail = available_memory()
    if avail is not None and need > MEMORY_FRACTION * avail:
        raise ScenarioError(
            f"simulation.output_dt: {n_out:.3g} output samples need about {need / 2**30:.3g} GiB, "
            f"over {MEMORY_FRACTION:.0%} of the {avail / 2**30:.3g} GiB available; raise "
            f"simulation.output_dt or shorten simulation.duration"
        )


def _validate_simulation(raw, model) -> dict:
    """``[simulation]``: the table's checks (:func:`_simulation_table`), then whether the
    output of such a run fits in the memory free now."""
    out = _simulation_table(raw, model)
    _check_output_memory(output_samples(out), model)
    return out


def output_samples(sim: Mapping[str, Any]) -> int:
    """The number of output samples of a validated ``[simulation]`` table's run (an upper
    bound for the continuous mode's grid)."""
    duration, dt = sim["duration"], sim["output_dt"]
    if sim["mode"] == "sampled":
        return round(duration / dt) + 1
    return math.floor(duration / dt + 1e-9) + 2


def _simulation_table(raw, model) -> dict:
    """``[simulation]``'s checks that read the table alone (``model`` unused)."""
    sec = Section(raw, "simulation")
    duration = sec.take("duration", number(positive=True), default=5.0)
    if duration > MAX_DURATION:
        raise ScenarioError(
            f"simulation.duration: must be at most {MAX_DURATION:.0e} s (about "
            f"{MAX_DURATION / 86400:.3g} days), got {duration:g}"
        )
    dt = sec.take("output_dt", number(positive=True), default=1e-3)
    if dt > duration:
        raise ScenarioError(
            f"simulation.output_dt: must not exceed duration ({duration}), got {dt}"
        )
    if duration / dt > MAX_OUTPUT_SAMPLES:
        raise ScenarioError(
            f"simulation.output_dt: too many output samples (over {MAX_OUTPUT_SAMPLES:.0e})"
        )
    mode = sec.take("mode", choice("continuous", "sampled"), default="continuous")
    sec.take("max_wall_s", number(positive=True), default=DEFAULT_MAX_WALL_S)
    if mode == "sampled":
        sec.only(CONTINUOUS_KEYS, "with mode = 'continuous'")
        rate = sec.take("rate_hz", number(positive=True), default=1000.0)
        substeps = sec.take("substeps", number(positive=True, integer=True), default=4)
        # "auto": the compiled loop wherever it applies, else the Python sampled loop
        sec.take("engine", choice("auto", "compiled", "python"), default="auto")
        if abs(round(duration * rate) - duration * rate) > 1e-6:
            raise ScenarioError(
                f"simulation.rate_hz: duration {duration} s must be a whole number of samples"
            )
        if duration * rate > MAX_SAMPLES:
            raise ScenarioError(
                f"simulation.rate_hz: {duration * rate:.3g} samples is over the limit of "
                f"{MAX_SAMPLES:.0e}; shorten the run or lower the rate"
            )
        if substeps > MAX_SUBSTEPS:
            raise ScenarioError(
                f"simulation.substeps: must be at most {MAX_SUBSTEPS}, got {substeps}"
            )
        if duration * rate * substeps > MAX_PLANT_STEPS:
            raise ScenarioError(
                f"simulation.substeps: {duration * rate:.3g} samples (duration x rate_hz) x "
                f"{substeps} substeps is {duration * rate * substeps:.3g} plant steps, over the "
                f"limit of {MAX_PLANT_STEPS:.0e}; shorten simulation.duration or lower "
                f"simulation.rate_hz or simulation.substeps"
            )
        every = dt * rate
        if abs(every - round(every)) > 1e-6 * max(1.0, every) or round(every) < 1:
            raise ScenarioError(
                f"simulation.output_dt: must be a whole number of sample periods (1/rate_hz = "
                f"{1.0 / rate:g} s) in sampled mode, got {dt}"
            )
        n_out = duration / dt
        if abs(n_out - round(n_out)) > 1e-6 * max(1.0, n_out):
            raise ScenarioError(
                f"simulation.output_dt: duration {duration} s must be a whole number of output "
                f"steps in sampled mode, got output_dt = {dt}"
            )
    else:
        sec.only(SAMPLED_KEYS, "with mode = 'sampled'")
        sec.take("method", choice(*METHODS), default="DOP853")
        rtol = sec.take("rtol", number(positive=True), default=1e-8)
        if rtol >= 1.0:
            raise ScenarioError(f"simulation.rtol: must be below 1, got {rtol}")
        if rtol < MIN_RTOL:
            raise ScenarioError(
                f"simulation.rtol: must be at least {MIN_RTOL:.3g} (100 x machine epsilon, the "
                f"smallest solve_ivp uses), got {rtol:g}"
            )
        sec.take("atol", number(positive=True), default=1e-10)
        sec.take(
            "max_evaluations", number(positive=True, integer=True), default=DEFAULT_MAX_EVALUATIONS
        )
    return sec.finish()


def _validate_drift_monitor(raw, model) -> dict:
    """``[drift_monitor]``: the input-scaling drift monitor (analysis/drift.py)."""
    n, p = model.dof, model.n_parameters
    sec = Section(raw, "drift_monitor")
    sec.take("enabled", boolean, default=True)
    sec.take("tolerance", number(positive=True), default=None)
    sec.take("expected_ratio", vector(n, positive=True), default=None)
    sec.take("nominal_parameters", vector(p), default=None)
    # the excitation gate (analysis/excitation.py): sliding window T, s, and the threshold on
    # lambda_min / lambda_max of each row's windowed information matrix normalised by its diagonal
    sec.take("excitation_window", number(positive=True), default=5.0)
    threshold = sec.take("excitation_threshold", number(positive=True), default=1e-3)
    if threshold > 1.0:
        raise sec.error(
            "excitation_threshold", f"must lie in (0, 1] (a ratio of eigenvalues), got {threshold}"
        )
    return sec.finish()


def _cross_check(out: dict) -> None:
    """Checks that span sections."""
    plant, ctrl, sim = out["plant"], out["controller"], out["simulation"]
    key = _sensor_in_use(plant)
    if key is not None and sim["mode"] != "sampled":
        raise ScenarioError(
            f"plant.{key}: a sensor fault acts once per sample; it needs "
            f"simulation.mode = 'sampled', got {sim['mode']!r}"
        )
    if ctrl["law"] == "concurrent-learning" and sim["mode"] != "sampled":
        raise ScenarioError(
            "controller.law: 'concurrent-learning' records its history stack at the samples; it "
            f"needs simulation.mode = 'sampled', got {sim['mode']!r}"
        )
    if ctrl.get("anti_windup", "none") != "none" and plant["torque_limit"] in (None, "none"):
        raise ScenarioError(
            "controller.anti_windup: needs plant.torque_limit (the limits it acts on)"
        )
    payload = plant["payload"]
    if payload is not None and payload["at"] >= sim["duration"]:
        raise ScenarioError(
            f"plant.payload.at: must be inside the run [0, {sim['duration']}) s, got "
            f"{payload['at']}"
        )
    change = plant["input_scaling_change"]
    if change is not None and change["at"] >= sim["duration"]:
        raise ScenarioError(
            "plant.input_scaling_change.at: must be inside the run "
            f"(duration {sim['duration']} s), got {change['at']}"
        )
