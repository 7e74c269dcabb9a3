"""Comparisons of control laws: laws x robots x conditions x seeds on one interface, one table.

A suite file (TOML) holds the laws, robots and conditions as data::

    seeds = 3                      # seeds of a random condition (one with vary or seed_key)
    seed = 0
    recovery_threshold = 0.02      # rad, on the norm of the tracking error (recovery time)
    unstable_error = 1.0           # rad: a finished run whose error norm ever exceeds it failed
    rank_by = "rms_error"          # the metric that ranks the laws of a robot and condition
    worst = 3                      # per law, the worst runs listed in summary.json (0: none,
                                   # and no figure of the worst run of each law)
    chunk_size = 6                 # runs per chunk file (the unit of --resume)
    [laws.adaptive]                # name -> the [controller] table of a scenario
    law = "adaptive"               # (default: the name); enabled = false skips a law
    K = 20.0
    gamma = 1.0
    [robots.two-link]              # name -> a base scenario without [controller]
    base = "two-link.toml"         # optional, relative to the suite; the sections below go over it
    robot = { model = "two-link-paper" }
    trajectory = { kind = "waypoints", q0 = [0, 0], points = [[1, 2]], durations = [1] }
    simulation = { mode = "sampled", duration = 4.0, output_dt = 0.01 }
    controller = { filter = { lambda = 5.0 } }   # keys every law takes
    gains = { K = [20.0, 20.0] }  # this robot's value of a key, for each law whose table has it
                                  # (a key no law of the suite has is refused)
    laws.computed-torque = { Kp = 100.0 }        # this robot's changes to one law
    laws.composite = { enabled = false }         # a law this robot does not run
    [conditions.drift]             # name -> scenario overrides
    set = { "plant.delay_samples" = 2, "plant.torque_limit" = { each = 30.0 } }
    vary = { "plant.input_scaling" = { uniform = [0.5, 1.5] } }   # sweep distributions
    seed_key = "plant.noise.seed"  # the run's seed goes there
    step = { joint = 1, factor = 0.5, at = 2.0 }  # a_joint -> factor a_joint at t = at (not
                                   # beside a plant.input_scaling_change)
    change_at = 2.0                # time of the change for the recovery time, inside the run
                                   # (default: the plant's input_scaling_change.at or payload.at)
    robots.panda = { set = { ... } }               # this robot's changes to the condition

Each run's scenario is the robot's base, the law's controller (over the robot's ``controller``,
with the robot's ``gains`` and ``laws.<law>``), the condition's ``set`` (``{ each = x }`` is x
for every joint), ``step`` and ``vary`` draws. A condition never sets ``controller.law`` (a
run's law is its label: a law is added in ``[laws]``). The draws and the run seed depend on
(suite seed, robot, condition, seed index) only, so every law meets the same drawn conditions.
A deterministic condition (no ``vary``, no ``seed_key``) runs once. Every cell is validated
before anything runs; an unknown law, robot, condition or key is a one-line error naming the
law, robot or condition at fault.

The runs go through the sweep machinery (:mod:`adaptarm.backends`, the chunk files and manifest
of :func:`adaptarm.io.output_folder`, ``--resume``). Outputs: ``runs.parquet`` (one row per
run), ``ranking.parquet`` (per robot and condition, the laws ranked), ``summary.json`` (its
``by_condition`` rows are ``{"law": name, "mean_rank": {condition: mean rank}}``),
``report.md``, ``report.html`` and ``plots/``.

Metrics of a run: ``rms_error`` (RMS over the run of the tracking error norm |e|, rad),
``final_error`` (|e(T)|), ``max_error`` (max |e|), ``peak_torque`` (max |tau_i|, N m),
``rms_torque`` (RMS of |tau|), ``parameter_error`` (|P_hat(T) - M(A_hat A^-1) P|, Eq. 24, with
the A in force at T), ``recovery_time`` (below) and ``status``/``failure``.

Recovery time: for a run with a change at t_c, the time from t_c to the first output sample
after which |e| stays below ``recovery_threshold`` until the end; 0 if |e| never reaches the
threshold after t_c; NaN with ``recovery = "never"`` if |e| is at or above it at the last
sample; NaN with ``recovery = "n/a"`` without a change.

Failures (counted, the study goes on): ``non-finite`` (the state became non-finite),
``not-definite`` (D(q) lost positive definiteness), ``unstable`` (finished, but |e| exceeded
``unstable_error``), ``error`` (any other error of the run).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import AdaptarmError, ScenarioError
from .scenario import SECTIONS, Section, load_scenario, number, plain, read_toml, string
from .sweep import (CHUNK_DIR, PLAN_WINDOW, SweepSpec, _flat, _validate_vary, _windows,
                    describe_inputs, draw_inputs, run_scenario)

#: the metrics that can rank laws (lower is better)
RANK_METRICS = ("rms_error", "final_error", "max_error", "peak_torque", "rms_torque",
                "parameter_error", "recovery_time")
FAILURES = ("non-finite", "not-definite", "unstable", "error")
MAX_RUNS = 100_000
MAX_SEEDS = 1000
STATE_FILE = "compare.json"
TABLE = "runs.parquet"
RANKING = "ranking.parquet"
SUITES_PACKAGE = "adaptarm.suites"
#: sections a robot may give (its base scenario, without the controller's law)
ROBOT_SECTIONS = ("robot", "plant", "trajectory", "simulation", "drift_monitor")


class CompareError(AdaptarmError):
    """A comparison cannot run (suite file, output folder)."""


# ------------------------------------------------------------------------------- the suite
@dataclass(frozen=True)
class Run:
    """One run of the suite: its labels, scenario and what its metrics need."""

    index: int
    law: str
    robot: str
    condition: str
    seed_index: int
    seed: int
    scenario: dict[str, Any]
    change_at: float | None
    threshold: float
    inputs: str = ""
    input_values: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class CompareSpec:
    """A validated suite: the runs in order (robot, condition, seed, law) and the settings."""

    runs: tuple[Run, ...]
    laws: tuple[str, ...]
    robots: tuple[str, ...]
    conditions: tuple[str, ...]
    seeds: int
    seed: int
    rank_by: str = "rms_error"
    unstable_error: float = 1.0
    chunk_size: int = 6
    worst: int = 3
    source: str | None = None
    name: str = "suite"
    skipped: dict = field(default_factory=dict, compare=False)
    input_columns: tuple[str, ...] = ()

    def fingerprint(self) -> str:
        """Hash of everything that determines the table (not chunk layout or workers)."""
        data = dict(runs=[[r.law, r.robot, r.condition, r.seed_index, r.seed, r.scenario,
                           r.change_at, r.threshold] for r in self.runs],
                    unstable_error=self.unstable_error, chunk_size=self.chunk_size,
                    input_columns=list(self.input_columns))
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def chunks(self) -> list[tuple[int, int]]:
        """Fixed (start, stop) run ranges of ``chunk_size`` runs."""
        n = len(self.runs)
        return [(a, min(a + self.chunk_size, n)) for a in range(0, n, self.chunk_size)]


def _table(path: str, v) -> dict:
    v = plain(v, path)
    if not isinstance(v, Mapping):
        raise ScenarioError(f"{path}: must be a table, got {v!r}"[:200])
    return dict(v)


def _names(path: str, v) -> dict[str, dict]:
    """A table of named tables (laws, robots, conditions), in file order, non-empty."""
    t = _table(path, v)
    if not t:
        raise ScenarioError(f"{path}: must name at least one entry")
    for k, x in t.items():
        _table(f"{path}.{k}", x)
    return t


def _merge(dst: dict, src: Mapping) -> dict:
    """``src`` over ``dst``, tables merged key by key (a copy)."""
    out = copy.deepcopy(dst)
    for k, v in src.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _set_path(d: dict, parts: list[str], value) -> None:
    for k in parts[:-1]:
        if not isinstance(d.get(k), dict):
            d[k] = {}
        d = d[k]
    d[parts[-1]] = value


def _dotted(path: str, key: str) -> list[str]:
    parts = str(key).split(".")
    if len(parts) < 2 or parts[0] not in SECTIONS or not all(parts):
        raise ScenarioError(f'{path}."{key}": must be a dotted scenario key such as '
                            f'"plant.delay_samples" (sections: {", ".join(SECTIONS)})')
    return parts


def _stable_seed(*parts) -> int:
    """A seed from names (the same in every process and Python)."""
    h = hashlib.sha256(json.dumps(parts).encode()).digest()
    return int.from_bytes(h[:4], "little")


def _expand(value, n: int):
    """``{ each = x }`` -> [x] * n, recursively; anything else as is."""
    if isinstance(value, Mapping):
        if set(value) == {"each"}:
            return [copy.deepcopy(value["each"]) for _ in range(n)]
        return {k: _expand(v, n) for k, v in value.items()}
    return copy.deepcopy(value)


def _read_robot(path: str, raw: Mapping, folder: Path) -> dict:
    """A robot entry: base (file) and sections merged over it, gains, laws overrides."""
    sec = Section(raw, path)
    base: dict = {}
    if sec.has("base"):
        file = sec.take("base", string)
        base = read_toml(folder / file, what="scenario file")
        if "controller" in base:
            base = dict(base)
            base["controller"] = {k: v for k, v in base["controller"].items() if k != "law"}
    for name in ROBOT_SECTIONS + ("controller",):
        if sec.has(name):
            part = sec.take(name, _table)
            if name == "controller" and "law" in part:
                raise ScenarioError(f"{path}.controller.law: the law comes from [laws]; give a "
                                    "robot's changes to one law in robots.<name>.laws.<law>")
            base = _merge(base, {name: part})
    if "robot" not in base:
        raise ScenarioError(f"{path}: needs a robot section (robot = {{ model = ... }}) or a base "
                            "scenario file")
    gains = sec.take("gains", _table, default={})
    laws = sec.take("laws", lambda p, v: _names(p, v), default={})
    laws, skip = dict(laws), []
    for lname, table in laws.items():  # robots.<name>.laws.<law> = { enabled = false }
        table = dict(table)
        if not _bool(f"{path}.laws.{lname}.enabled", table.pop("enabled", True)):
            skip.append(lname)
        laws[lname] = table
    threshold = sec.take("recovery_threshold", number(positive=True), default=None)
    sec.finish()
    return {"base": base, "gains": gains, "laws": laws, "skip": tuple(skip),
            "threshold": threshold}


def _read_condition(path: str, raw: Mapping, robots: Mapping) -> dict:
    sec = Section(raw, path)
    enabled = sec.take("enabled", lambda p, v: _bool(p, v), default=True)
    out = {"enabled": enabled}
    out.update(_condition_body(sec, path))
    per = sec.take("robots", lambda p, v: _names(p, v), default={})
    sec.finish()
    out["robots"] = {}
    for name, body in per.items():
        if name not in robots:
            raise _unknown(f"{path}.robots.{name}", "robot", name, robots)
        s = Section(body, f"{path}.robots.{name}")
        out["robots"][name] = _condition_body(s, s.path)
        s.finish()
    return out


def _bool(path, v):
    if not isinstance(v, bool):
        raise ScenarioError(f"{path}: must be true or false, got {v!r}")
    return v


def _condition_key(path: str, key: str) -> list[str]:
    """A condition's dotted key; never the law (a run's law is its label in the table)."""
    parts = _dotted(path, key)
    if parts[:2] == ["controller", "law"]:
        raise ScenarioError(f'{path}."{key}": a condition cannot change the law (the law '
                            "comes from [laws]; add a law there instead)")
    return parts


def _condition_body(sec: Section, path: str) -> dict:
    fixed = sec.take("set", _table, default={})
    for k in fixed:
        _condition_key(f"{path}.set", k)
    vary = sec.take("vary", _table, default={})
    for k in vary:
        _condition_key(f"{path}.vary", k)
    seed_key = sec.take("seed_key", string, default=None)
    if seed_key is not None:
        _condition_key(f"{path}.seed_key", seed_key)
    step = sec.take("step", _table, default=None)
    if step is not None:
        s = Section(step, f"{path}.step")
        s.take("joint", number(positive=True, integer=True))
        s.take("factor", number(positive=True))
        s.take("at", number(nonneg=True))
        step = s.finish()
    change_at = sec.take("change_at", number(nonneg=True), default=None)
    return {"set": fixed, "vary": vary, "seed_key": seed_key, "step": step,
            "change_at": change_at}


def _unknown(path: str, what: str, name: str, known) -> ScenarioError:
    import difflib

    hint = difflib.get_close_matches(str(name), list(known), n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    return ScenarioError(f"{path}: unknown {what} {name!r}{extra}; the suite defines "
                         f"{', '.join(map(repr, known)) or 'none'}")


def _known_laws() -> tuple[str, ...]:
    from .control.catalogue import LAWS

    return tuple(LAWS)


def suite_path(name: str) -> str:
    """Path of the built-in suite ``name`` (``src/adaptarm/suites/<name>.toml``)."""
    names = builtin_suites()
    if name not in names:
        raise _unknown("--suite", "built-in suite", name, names)
    return os.fspath(resources.files(SUITES_PACKAGE) / f"{name}.toml")


def builtin_suites() -> list[str]:
    """Names of the suites shipped with adaptarm."""
    folder = resources.files(SUITES_PACKAGE)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_suite(path_or_dict, *, source: str | None = None) -> CompareSpec:
    """Read and validate a suite (TOML path or dict) into its runs.

    Raises
    ------
    ScenarioError
        One line naming the key, law, robot or condition at fault.
    """
    if isinstance(path_or_dict, (str, os.PathLike)):
        source = os.fspath(path_or_dict)
        raw = read_toml(path_or_dict, what="suite file")
    else:
        if not isinstance(path_or_dict, Mapping):
            raise ScenarioError(f"suite must be a path or a table, got "
                                f"{type(path_or_dict).__name__}")
        raw = plain(path_or_dict, "suite")
    folder = Path(source).parent if source else Path.cwd()
    sec = Section(raw, "suite")
    name = sec.take("name", string, default=Path(source).stem if source else "suite")
    seeds = sec.take("seeds", number(positive=True, integer=True), default=1)
    if seeds > MAX_SEEDS:
        raise ScenarioError(f"suite.seeds: must be at most {MAX_SEEDS}, got {seeds}")
    seed = sec.take("seed", number(nonneg=True, integer=True), default=0)
    threshold = sec.take("recovery_threshold", number(positive=True), default=0.02)
    unstable = sec.take("unstable_error", number(positive=True), default=1.0)
    rank_by = sec.take("rank_by", lambda p, v: _choice(p, v, RANK_METRICS), default="rms_error")
    chunk = sec.take("chunk_size", number(positive=True, integer=True), default=6)
    worst = sec.take("worst", number(nonneg=True, integer=True), default=3)
    if worst > 20:
        raise ScenarioError(f"suite.worst: must be at most 20, got {worst}")
    laws_raw = sec.take("laws", lambda p, v: _names(p, v))
    robots_raw = sec.take("robots", lambda p, v: _names(p, v))
    conds_raw = sec.take("conditions", lambda p, v: _names(p, v))
    sec.finish()

    known = _known_laws()
    laws: dict[str, dict] = {}
    skipped: dict[str, list[str]] = {"laws": [], "conditions": []}
    for lname, table in laws_raw.items():
        table = dict(table)
        enabled = _bool(f"suite.laws.{lname}.enabled", table.pop("enabled", True))
        table.setdefault("law", lname)
        if not enabled:
            skipped["laws"].append(lname)
            continue
        law = table["law"]
        if not isinstance(law, str) or (known and law not in known):
            raise ScenarioError(
                f"suite.laws.{lname}: unknown law {law!r}; this adaptarm has "
                f"{', '.join(map(repr, known))} (set enabled = false to keep it listed)")
        laws[lname] = table
    if not laws:
        raise ScenarioError("suite.laws: no law is enabled")
    robots = {r: _read_robot(f"suite.robots.{r}", t, folder) for r, t in robots_raw.items()}
    # a robot's gains replace the keys a law has: a key no law has would be ignored
    law_keys = list(dict.fromkeys(k for t in laws_raw.values() for k in t
                                  if k not in ("law", "enabled")))
    for r, rob in robots.items():
        for lname in rob["laws"]:
            if lname not in laws_raw:
                raise _unknown(f"suite.robots.{r}.laws.{lname}", "law", lname, list(laws_raw))
        for k in rob["gains"]:
            if k not in law_keys:
                raise _unknown(f"suite.robots.{r}.gains.{k}", "law key", k, law_keys)
    conditions: dict[str, dict] = {}
    for cname, table in conds_raw.items():
        cond = _read_condition(f"suite.conditions.{cname}", table, robots)
        if not cond["enabled"]:
            skipped["conditions"].append(cname)
            continue
        conditions[cname] = cond
    if not conditions:
        raise ScenarioError("suite.conditions: no condition is enabled")

    runs: list[Run] = []
    for rname, rob in robots.items():
        for cname, cond in conditions.items():
            random = bool(cond["vary"] or cond["seed_key"]
                          or any(c["vary"] or c["seed_key"] for c in cond["robots"].values()))
            n_seeds = seeds if random else 1
            cells = {lname: _cell(lname, laws[lname], rname, rob, cname, cond, seed)
                     for lname in laws if lname not in rob["skip"]}
            for k in range(n_seeds):
                for lname, (spec, body) in cells.items():
                    runs.append(_make_run(len(runs), lname, rname, cname, k, spec, body,
                                          rob["threshold"] or threshold))
                    if len(runs) > MAX_RUNS:
                        raise ScenarioError(f"suite: more than {MAX_RUNS} runs; fewer seeds, "
                                            "laws, robots or conditions")
    input_columns = tuple(dict.fromkeys(c for r in runs for c in r.input_values))
    return CompareSpec(runs=tuple(runs), laws=tuple(laws), robots=tuple(robots),
                       conditions=tuple(conditions), seeds=seeds, seed=seed, rank_by=rank_by,
                       unstable_error=unstable, chunk_size=chunk, worst=worst, source=source,
                       name=name, skipped=skipped, input_columns=input_columns)


def _choice(path, v, options):
    if v not in options:
        raise ScenarioError(f"{path}: must be one of {', '.join(map(repr, options))}, got {v!r}")
    return v


def _where(lname: str, rname: str, cname: str) -> str:
    return f"suite: law {lname!r} on robot {rname!r} under condition {cname!r}"


def _cell(lname, law, rname, rob, cname, cond, seed: int = 0):
    """The SweepSpec of one law x robot x condition (its draws are keyed by robot and
    condition only) and the condition's body for this robot."""
    where = _where(lname, rname, cname)
    scn = copy.deepcopy(rob["base"])
    ctrl = dict(scn.get("controller") or {})
    table = dict(law)
    for k, v in rob["gains"].items():
        if k in table:
            table[k] = copy.deepcopy(v)
    table = _merge(table, rob["laws"].get(lname, {}))
    scn["controller"] = _merge(ctrl, table)
    body = dict(cond)
    extra = cond["robots"].get(rname)
    if extra:
        body = dict(body)
        body["set"] = {**cond["set"], **extra["set"]}
        body["vary"] = {**cond["vary"], **extra["vary"]}
        for k in ("seed_key", "step", "change_at"):
            if extra[k] is not None:
                body[k] = extra[k]
    try:
        n = load_scenario(scn).model().dof
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    for key, val in body["set"].items():
        _set_path(scn, key.split("."), _expand(val, n))
    try:
        base = load_scenario(scn).to_dict()
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    try:
        vary = tuple(_validate_vary(f'suite.conditions.{cname}.vary."{k}"', k, v, base)
                     for k, v in body["vary"].items())
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    if body["seed_key"] is not None and _lookup(base, body["seed_key"]) is KeyError:
        raise ScenarioError(f"{where}: suite.conditions.{cname}.seed_key: the scenario has no "
                            f"key {body['seed_key']!r} (set it in the condition's set)")
    if body["step"] is not None and body["step"]["joint"] > n:
        raise ScenarioError(f"{where}: suite.conditions.{cname}.step.joint: must be at most "
                            f"{n} (the robot's joints), got {body['step']['joint']}")
    if body["step"] is not None and base["plant"].get("input_scaling_change") is not None:
        raise ScenarioError(f"{where}: suite.conditions.{cname}.step: the scenario already has a "
                            "plant.input_scaling_change (from the condition's set or the robot); "
                            "give one or the other")
    spec = SweepSpec(base=base, runs=1, seed=0, vary=vary, seed_key=body["seed_key"],
                     extra={"where": where, "key": [seed, rname, cname]})
    return spec, body


def _lookup(d, key: str):
    for k in key.split("."):
        if not isinstance(d, Mapping) or k not in d:
            return KeyError
        d = d[k]
    return d


def _make_run(index, lname, rname, cname, k, spec: SweepSpec, body, threshold) -> Run:
    import dataclasses

    draw_spec = dataclasses.replace(spec, seed=_stable_seed(*spec.extra["key"]))
    run_seed, inputs = draw_inputs(draw_spec, k)
    scn = run_scenario(draw_spec, run_seed, inputs)
    step = body["step"]
    if step is not None:
        to = list(scn["plant"]["input_scaling"])
        to[step["joint"] - 1] *= step["factor"]
        scn["plant"]["input_scaling_change"] = {"kind": "step", "at": step["at"], "to": to}
    try:
        scn = load_scenario(scn).to_dict()
    except ScenarioError as exc:
        raise ScenarioError(f"{spec.extra['where']} (seed {k}): {exc}") from None
    change_at = body["change_at"]
    duration = float(scn["simulation"]["duration"])
    if change_at is not None and change_at >= duration:
        raise ScenarioError(f"{spec.extra['where']}: suite.conditions.{cname}.change_at: must be "
                            f"inside the run [0, {duration:g}) s, got {change_at:g}")
    if change_at is None:
        plant = scn["plant"]
        for key in ("input_scaling_change", "payload"):
            if isinstance(plant.get(key), Mapping) and "at" in plant[key]:
                change_at = float(plant[key]["at"])
                break
    values = {c: x for v in spec.vary for c, x in zip(v.columns(), _flat(inputs[v.key]))}
    return Run(index=index, law=lname, robot=rname, condition=cname, seed_index=k,
               seed=run_seed, scenario=scn, change_at=change_at, threshold=float(threshold),
               inputs=describe_inputs(inputs) if inputs else "", input_values=values)


# ----------------------------------------------------------------------------- the metrics
def recovery_time(t, e, t_change: float, threshold: float) -> float:
    """Seconds from ``t_change`` until |e| stays below ``threshold`` to the end of the run.

    Parameters
    ----------
    t : array_like, shape (N,)
        Output times (s).
    e : array_like, shape (N, n)
        Tracking error (rad).
    t_change : float
        Time of the change (s).
    threshold : float
        Bound on the error norm (rad).

    Returns
    -------
    float
        0 if |e| < threshold at every sample from ``t_change`` on; the time from ``t_change``
        to the first sample after the last one with |e| >= threshold; NaN ("never") if that
        last one is the run's last sample (or no sample lies after ``t_change``).
    """
    t = np.asarray(t, float)
    norm = np.linalg.norm(np.asarray(e, float).reshape(t.size, -1), axis=1)
    after = t >= t_change - 1e-9
    if not after.any():
        return math.nan
    bad = after & ~(norm < threshold)  # NaN counts as above
    if not bad.any():
        return 0.0
    last = int(np.flatnonzero(bad)[-1])
    if last == t.size - 1:
        return math.nan
    return float(t[last + 1] - t_change)


def failure_kind(status: str) -> str:
    """``""`` for ``"ok"``, else one of :data:`FAILURES` from a run's status line."""
    if status == "ok":
        return ""
    if "non-finite" in status:
        return "non-finite"
    if "definite" in status:
        return "not-definite"
    if status.startswith("unstable"):
        return "unstable"
    return "error"


SCALARS = ("rms_error", "final_error", "max_error", "peak_torque", "rms_torque",
           "parameter_error", "parameter_error_to_true", "recovery_time", "change_at",
           "lyapunov_max_increase", "duration")
JOINT_LISTS = ("rms_error_joints", "final_error_joints", "peak_torque_joints")


def _target_at_end(res) -> np.ndarray:
    """M(A_hat A^-1) P (Eq. 24) at the end of the run: the Result's target at T (after a
    payload change where the Result gives ``target_parameters_at``), rescaled from the A before
    a change of A to the A in force at T (M(L) of Eq. 10 is diagonal: the factors multiply)."""
    at = getattr(res, "target_parameters_at", None)
    target = np.asarray(at(res.t[-1]) if at is not None else res.target_parameters, float)
    A_t = (res.extra or {}).get("input_scaling")
    if A_t is None:
        return target
    A0 = np.asarray(res.input_scaling, float)
    A_T = np.asarray(A_t, float)[-1]
    from .scenario import load_scenario as _load

    model = _load(res.scenario).model()
    return target * model.block_scaling(A0 / A_T)


def run_metrics(res, run_change_at: float | None, threshold: float,
                unstable_error: float) -> dict[str, Any]:
    """The comparison row of one finished run (see the module notes)."""
    m = res.metrics()
    rms = np.asarray(m["rms_error"], float)
    fin = np.asarray(m["final_error"], float)
    peak = np.asarray(m["max_abs_torque"], float)
    enorm = np.linalg.norm(res.e, axis=1)
    tau = np.asarray(res.tau, float)
    target = _target_at_end(res)
    lyap = (m.get("lyapunov") or {}).get("max_increase")
    row = {
        "rms_error": float(np.linalg.norm(rms)),
        "final_error": float(np.linalg.norm(fin)),
        "max_error": float(np.max(enorm)) if enorm.size else math.nan,
        "peak_torque": float(np.max(peak)),
        "rms_torque": float(np.sqrt(np.mean(np.sum(tau**2, axis=1)))),
        "parameter_error": float(np.linalg.norm(res.P_hat[-1] - target)),
        "parameter_error_to_true": float(m["parameter_error"]["to_true"]),
        "lyapunov_max_increase": math.nan if lyap is None else float(lyap),
        "duration": float(m["duration"]),
        "rms_error_joints": rms.tolist(), "final_error_joints": fin.tolist(),
        "peak_torque_joints": peak.tolist(),
        "change_at": math.nan if run_change_at is None else float(run_change_at),
    }
    if run_change_at is None:
        row["recovery_time"], row["recovery"] = math.nan, "n/a"
    else:
        rt = recovery_time(res.t, res.e, run_change_at, threshold)
        row["recovery_time"] = rt
        row["recovery"] = "never" if math.isnan(rt) else "recovered"
    finite = all(math.isfinite(row[k]) for k in ("rms_error", "max_error", "peak_torque"))
    if not finite:
        row["status"] = "unstable: non-finite error or torque in the output"
    elif row["max_error"] > unstable_error:
        row["status"] = (f"unstable: the tracking error norm reached {row['max_error']:.3g} rad "
                         f"(over unstable_error = {unstable_error:g})")
    else:
        row["status"] = "ok"
    return row


def _failed_row(status: str, change_at) -> dict[str, Any]:
    row: dict[str, Any] = {k: math.nan for k in SCALARS}
    row.update({k: [] for k in JOINT_LISTS})
    row["change_at"] = math.nan if change_at is None else float(change_at)
    row["recovery"] = "n/a" if change_at is None else "never"
    row["status"] = status
    return row


def run_compare_chunk(payload: dict[str, Any]) -> dict[str, Any]:
    """Worker entry point: simulate the runs of one chunk, return their columns.

    ``payload``: ``start``, ``stop``, ``runs`` (dicts with the fields of :class:`Run`) and
    ``unstable_error``.
    """
    from .runner import simulate

    rows = []
    for r in payload["runs"]:
        try:
            res = simulate(r["scenario"])
            row = run_metrics(res, r["change_at"], r["threshold"], payload["unstable_error"])
            row["engine"] = res.solver.get("engine", res.solver.get("mode", ""))
        except AdaptarmError as exc:
            row = _failed_row(f"error: {exc}", r["change_at"])
            row["engine"] = ""
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            row = _failed_row(f"error: {type(exc).__name__}: {exc}", r["change_at"])
            row["engine"] = ""
        row["failure"] = failure_kind(row["status"])
        row.update(run=r["index"], law=r["law"], robot=r["robot"], condition=r["condition"],
                   seed_index=r["seed_index"], seed=r["seed"], inputs=r["inputs"],
                   dof=len(r["scenario"]["plant"]["input_scaling"]))
        values = r.get("input_values") or {}
        row.update({c: float(values.get(c, math.nan)) for c in payload.get("input_columns", ())})
        rows.append(row)
    names = _schema(payload.get("input_columns", ())).names
    cols = {name: [row[name] for row in rows] for name in names}
    return {"start": payload["start"], "stop": payload["stop"], "columns": cols}


def _schema(input_columns=()):
    """runs.parquet: labels, the varied inputs (one float column per element, as in a sweep;
    NaN in a run that does not vary it), the metrics, the status."""
    import pyarrow as pa

    fields = [pa.field("run", pa.int64()), pa.field("law", pa.string()),
              pa.field("robot", pa.string()), pa.field("condition", pa.string()),
              pa.field("seed_index", pa.int64()), pa.field("seed", pa.int64()),
              pa.field("dof", pa.int64())]
    fields += [pa.field(c, pa.float64()) for c in input_columns]
    fields += [pa.field(c, pa.float64()) for c in SCALARS]
    fields += [pa.field(c, pa.list_(pa.float64())) for c in JOINT_LISTS]
    fields += [pa.field(c, pa.string()) for c in ("recovery", "status", "failure", "engine",
                                                  "inputs")]
    return pa.schema(fields)


# -------------------------------------------------------------------------------- the study
@dataclass
class CompareOutcome:
    """What :func:`run_compare` did."""

    out: Path
    runs: int
    ran: int
    reused: int
    failed: int


def _chunk_rel(a: int, b: int) -> str:
    return f"{CHUNK_DIR}/runs-{a:07d}-{b:07d}.parquet"


def _payload(spec: CompareSpec, a: int, b: int) -> dict[str, Any]:
    return {"start": a, "stop": b, "unstable_error": spec.unstable_error,
            "input_columns": list(spec.input_columns),
            "runs": [{"index": r.index, "law": r.law, "robot": r.robot,
                      "condition": r.condition, "seed_index": r.seed_index, "seed": r.seed,
                      "scenario": r.scenario, "change_at": r.change_at,
                      "threshold": r.threshold, "inputs": r.inputs,
                      "input_values": r.input_values}
                     for r in spec.runs[a:b]]}


def run_compare(spec: CompareSpec, out, *, backend=None, resume: bool = False,
                progress: bool = True, plots: bool = True, command: str | None = None
                ) -> CompareOutcome:
    """Run (or finish, with ``resume``) a comparison into folder ``out``.

    Chunks of runs are written to ``chunks/`` as they finish (kept for ``--resume``), then
    ``runs.parquet``, ``ranking.parquet``, ``summary.json``, ``report.md``, ``report.html``
    and ``plots/``, all through :func:`adaptarm.io.output_folder` (atomic, recorded in the
    folder's manifest; a failure before any chunk finished leaves no folder).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from .backends import LocalBackend
    from .io import output_folder, write_json

    backend = backend if backend is not None else LocalBackend()
    schema = _schema(spec.input_columns)
    with output_folder(out, "compare", fingerprint=spec.fingerprint(), resume=resume) as folder:
        if not folder.has(STATE_FILE):
            folder.write_json(STATE_FILE, {"fingerprint": spec.fingerprint(),
                                           "runs": len(spec.runs), "source": spec.source,
                                           "name": spec.name})
        folder.ensure_dir(CHUNK_DIR)
        done = {c for c in spec.chunks() if folder.has(_chunk_rel(*c))}
        reused = sum(b - a for a, b in done)
        todo = (c for c in spec.chunks() if c not in done)
        bar = tqdm(total=len(spec.runs), initial=reused, unit="run", desc="compare",
                   file=sys.stderr, disable=not progress, dynamic_ncols=True)
        ran = 0
        try:
            with backend:
                for window in _windows(todo, PLAN_WINDOW):
                    payloads = (_payload(spec, a, b) for a, b in window)
                    for res in backend.map_unordered(run_compare_chunk, payloads):
                        table = pa.Table.from_pydict(res["columns"], schema=schema)
                        folder.write_with(_chunk_rel(res["start"], res["stop"]),
                                          lambda path, t=table: pq.write_table(t, path))
                        folder.keep = True
                        ran += res["stop"] - res["start"]
                        bar.update(res["stop"] - res["start"])
        finally:
            bar.close()
        table = pa.concat_tables([pq.read_table(folder.path / _chunk_rel(a, b), schema=schema)
                                  for a, b in spec.chunks()])
        ranking = rank(table, spec.rank_by)
        summary = summarize(table, ranking, spec)
        with folder.staged() as stage:
            pq.write_table(table, stage / TABLE)
            pq.write_table(pa.Table.from_pylist(ranking), stage / RANKING)
            write_json(stage / "summary.json", summary)
            figures = compare_figures(table, spec, stage / "plots") if plots else []
            (stage / "report.md").write_text(report_markdown(summary, ranking, figures, spec,
                                                             command=command))
            (stage / "report.html").write_text(report_html(
                summary, ranking, figures, spec, command=command))
    return CompareOutcome(out=Path(out), runs=len(spec.runs), ran=ran, reused=reused,
                          failed=summary["failed"])


# ------------------------------------------------------------------------ ranking, summary
def _col(table, name):
    return table[name].to_numpy(zero_copy_only=False)


def rank(table, rank_by: str = "rms_error") -> list[dict[str, Any]]:
    """Per robot and condition, the laws ranked: fewest failed runs first, then the lowest
    mean of ``rank_by`` over the successful runs (a "never" recovery counts as infinite).

    Returns one dict per (robot, condition, law) with ``rank`` (1 = best), ``runs``, ``ok``,
    ``failed``, ``failures`` (kinds and counts), the means of the metrics over the successful
    runs, the median recovery time and the number of runs that never recovered.
    """
    law, robot, cond = (table[c].to_pylist() for c in ("law", "robot", "condition"))
    status = table["status"].to_pylist()
    failure = table["failure"].to_pylist()
    recovery = table["recovery"].to_pylist()
    vals = {k: _col(table, k) for k in RANK_METRICS}
    out: list[dict[str, Any]] = []
    order_r = list(dict.fromkeys(robot))
    order_c = list(dict.fromkeys(cond))
    order_l = list(dict.fromkeys(law))
    idx: dict[tuple, list[int]] = {}
    for i, key in enumerate(zip(robot, cond, law)):
        idx.setdefault(key, []).append(i)
    for r in order_r:
        for c in order_c:
            group = []
            for lw in order_l:
                rows = idx.get((r, c, lw))
                if not rows:
                    continue
                ok = [i for i in rows if status[i] == "ok"]
                kinds: dict[str, int] = {}
                for i in rows:
                    if failure[i]:
                        kinds[failure[i]] = kinds.get(failure[i], 0) + 1
                entry: dict[str, Any] = {"robot": r, "condition": c, "law": lw,
                                         "runs": len(rows), "ok": len(ok),
                                         "failed": len(rows) - len(ok),
                                         "failures": ", ".join(f"{k} {v}" for k, v in
                                                               sorted(kinds.items()))}
                for k in RANK_METRICS:
                    x = vals[k][ok] if ok else np.array([])
                    if k == "recovery_time":
                        never = sum(1 for i in ok if recovery[i] == "never")
                        fin = x[np.isfinite(x)]
                        entry["recovery_time"] = float(np.median(fin)) if fin.size else math.nan
                        entry["never_recovered"] = never
                        entry["_key_recovery_time"] = (math.inf if never else
                                                       (float(np.mean(fin)) if fin.size
                                                        else math.nan))
                    else:
                        entry[k] = float(np.mean(x)) if x.size else math.nan
                group.append(entry)

            def key(e):
                v = e["_key_recovery_time"] if rank_by == "recovery_time" else e[rank_by]
                return (e["failed"] / e["runs"], math.inf if math.isnan(v) else v)

            group.sort(key=key)
            for k, e in enumerate(group):
                e["rank"] = k + 1
                del e["_key_recovery_time"]
            out += group
    cols = ["robot", "condition", "rank", "law", "runs", "ok", "failed", "failures",
            *RANK_METRICS, "never_recovered"]
    return [{c: e[c] for c in cols} for e in out]


def overall(ranking: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per law over every robot and condition: mean rank, wins (rank 1), cells, failed runs,
    median of the per-cell mean RMS error; best mean rank first."""
    laws = list(dict.fromkeys(e["law"] for e in ranking))
    out = []
    for lw in laws:
        es = [e for e in ranking if e["law"] == lw]
        rms = np.array([e["rms_error"] for e in es], float)
        rms = rms[np.isfinite(rms)]
        out.append({"law": lw, "mean_rank": float(np.mean([e["rank"] for e in es])),
                    "wins": sum(e["rank"] == 1 for e in es), "cells": len(es),
                    "runs": sum(e["runs"] for e in es), "failed": sum(e["failed"] for e in es),
                    "median_rms_error": float(np.median(rms)) if rms.size else math.nan})
    out.sort(key=lambda e: (e["mean_rank"], e["failed"]))
    return out


def by_condition(ranking: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per law (in the order of :func:`overall`), its mean rank over the robots under each
    condition: ``{"law": name, "mean_rank": {condition: mean rank}}`` (the conditions in a
    table of their own, so that no condition name meets a field name)."""
    conds = list(dict.fromkeys(e["condition"] for e in ranking))
    out = []
    for o in overall(ranking):
        ranks = {}
        for c in conds:
            r = [e["rank"] for e in ranking if e["law"] == o["law"] and e["condition"] == c]
            ranks[c] = float(np.mean(r)) if r else math.nan
        out.append({"law": o["law"], "mean_rank": ranks})
    return out


def _by_condition_table(summary: dict, conditions) -> tuple[list[dict], list, list[str]]:
    """The rows, column keys and headers of the table of :func:`by_condition` (a law column,
    then one per condition; the condition columns keyed apart from ``law``)."""
    rows = [{"law": row["law"], **{("condition", c): v for c, v in row["mean_rank"].items()}}
            for row in summary["by_condition"]]
    return rows, ["law", *(("condition", c) for c in conditions)], ["law", *conditions]


def summarize(table, ranking, spec: CompareSpec) -> dict[str, Any]:
    """summary.json: counts, the laws, robots and conditions (and the ones skipped), the
    overall ranking and the worst runs by ``rank_by``."""
    from .analysis.metrics import _clean

    status = table["status"].to_pylist()
    ok = np.array([s == "ok" for s in status])
    worst = worst_runs(table, spec.rank_by, spec.worst)
    failures = [{"run": int(r), "law": lw, "robot": ro, "condition": c, "status": s}
                for r, lw, ro, c, s in zip(table["run"].to_pylist(), table["law"].to_pylist(),
                                           table["robot"].to_pylist(),
                                           table["condition"].to_pylist(), status) if s != "ok"]
    return _clean({
        "name": spec.name, "runs": int(table.num_rows), "ok": int(ok.sum()),
        "failed": int((~ok).sum()), "seed": spec.seed, "seeds": spec.seeds,
        "rank_by": spec.rank_by, "laws": list(spec.laws), "robots": list(spec.robots),
        "conditions": list(spec.conditions), "skipped": spec.skipped,
        "unstable_error": spec.unstable_error,
        "recovery_threshold": sorted({r.threshold for r in spec.runs}),
        "overall": overall(ranking), "by_condition": by_condition(ranking),
        "worst_runs": worst, "failures": failures[:50],
    })


def worst_runs(table, rank_by: str, k: int) -> list[int]:
    """Per law, its ``k`` successful runs with the largest ``rank_by`` (``rms_error`` when
    ranking by recovery time), the laws in table order."""
    ok = np.array([s == "ok" for s in table["status"].to_pylist()])
    x = _col(table, rank_by if rank_by != "recovery_time" else "rms_error").astype(float)
    law = table["law"].to_pylist()
    out: list[int] = []
    for lw in dict.fromkeys(law):
        good = ok & np.isfinite(x) & np.array([v == lw for v in law])
        order = [i for i in np.argsort(-np.where(good, x, -np.inf), kind="stable") if good[i]]
        out += [int(table["run"][int(i)].as_py()) for i in order[:k]]
    return out


# --------------------------------------------------------------------------------- figures
def _text(name) -> str:
    """A law, robot or condition name as Matplotlib text shown as written (a ``$`` pair would
    otherwise be parsed as mathtext)."""
    return str(name).replace("$", r"\$")


def compare_figures(table, spec: CompareSpec, folder: Path) -> list[tuple[Path, str]]:
    """Box plots of the RMS error (and of ``rank_by``) per law, one panel per robot and
    condition; the worst runs' error norms over time (re-run with every signal kept)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .runner import simulate

    folder.mkdir(parents=True, exist_ok=True)
    out: list[tuple[Path, str]] = []
    ok = np.array([s == "ok" for s in table["status"].to_pylist()])
    law, robot, cond = (np.array(table[c].to_pylist(), dtype=object)
                        for c in ("law", "robot", "condition"))
    metrics = ["rms_error"] + ([spec.rank_by] if spec.rank_by != "rms_error" else [])
    for metric in metrics:
        x = _col(table, metric).astype(float)
        nr, nc = len(spec.robots), len(spec.conditions)
        fig, axes = plt.subplots(nr, nc, figsize=(2.2 * nc + 1.0, 2.6 * nr + 0.6),
                                 squeeze=False, sharey="row")
        for i, r in enumerate(spec.robots):
            for j, c in enumerate(spec.conditions):
                ax = axes[i, j]
                data, labels = [], []
                for lw in spec.laws:
                    sel = ok & (law == lw) & (robot == r) & (cond == c) & np.isfinite(x)
                    data.append(x[sel] if sel.any() else np.array([np.nan]))
                    labels.append(_text(lw))
                ax.boxplot(data, showfliers=True)
                ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right",
                              fontsize=7)
                finite = np.concatenate([d[np.isfinite(d)] for d in data])
                if finite.size and np.all(finite > 0):
                    ax.set_yscale("log")
                if i == 0:
                    ax.set_title(_text(c), fontsize=9)
                if j == 0:
                    ax.set_ylabel(f"{_text(r)}\n{metric}", fontsize=8)
                ax.tick_params(axis="y", labelsize=7)
        fig.suptitle(f"{metric} per law (successful runs), rows robots, columns conditions",
                     fontsize=10)
        fig.tight_layout()
        path = folder / f"box_{metric}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append((path, f"{metric} per law, robot and condition (box plots over seeds)"))
    worst = worst_runs(table, spec.rank_by, 1 if spec.worst else 0)
    if worst:
        fig, ax = plt.subplots(figsize=(8.0, 4.0))
        for run_i in worst:
            r = spec.runs[run_i]
            try:
                res = simulate(r.scenario)
            except AdaptarmError:
                continue
            line, = ax.plot(res.t, np.linalg.norm(res.e, axis=1),
                            label=_text(f"run {run_i}: {r.law}, {r.robot}, {r.condition}"))
            if r.change_at is not None:
                ax.axvline(r.change_at, color=line.get_color(), ls=":", lw=1)
                ax.axhline(r.threshold, color=line.get_color(), ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|e| (rad)")
        ax.legend(fontsize=7)
        ax.set_title(f"each law's worst run by {spec.rank_by}: tracking error norm (dotted: the "
                     "change, dashed: recovery threshold)", fontsize=9)
        fig.tight_layout()
        path = folder / "worst_runs.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append((path, "each law's worst run: tracking error norm over time"))
    return out


# ---------------------------------------------------------------------------------- report
def fmt(x) -> str:
    """A number for the tables: 3 significant digits, ``-`` for NaN."""
    if isinstance(x, float):
        return "-" if math.isnan(x) else f"{x:.3g}"
    return str(x)


RANK_COLUMNS = ("rank", "law", "runs", "failed", "rms_error", "final_error", "peak_torque",
                "rms_torque", "parameter_error", "recovery_time", "never_recovered")
OVERALL_COLUMNS = ("law", "mean_rank", "wins", "cells", "runs", "failed", "median_rms_error")


def markdown_table(rows: list[dict], columns, headers=None) -> str:
    """A Markdown table of ``rows`` (dicts) with ``columns`` (the keys; shown as ``headers``,
    default the keys)."""
    headers = list(columns) if headers is None else list(headers)
    lines = ["| " + " | ".join(map(str, headers)) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |")
    return "\n".join(lines)


def describe(summary: dict) -> str:
    """One paragraph: what ran and how it is ranked."""
    sk = summary.get("skipped") or {}
    skipped = "; ".join(f"{k} not enabled: {', '.join(v)}" for k, v in sk.items() if v)
    return (f"{summary['runs']} runs ({summary['ok']} ok, {summary['failed']} failed): laws "
            f"{', '.join(summary['laws'])} on robots {', '.join(summary['robots'])} under "
            f"conditions {', '.join(summary['conditions'])}; {summary['seeds']} seed(s) for a "
            f"random condition, seed {summary['seed']}. Per robot and condition the laws are "
            f"ranked by fewest failed runs, then by the mean {summary['rank_by']} over the "
            f"successful runs." + (f" ({skipped}.)" if skipped else ""))


def report_markdown(summary: dict, ranking: list[dict], figures, spec: CompareSpec, *,
                    command: str | None = None) -> str:
    """report.md: the overall ranking, the ranked table per robot and condition, failures."""
    parts = [f"# adaptarm compare: {spec.name}", ""]
    if command:
        parts += [f"Made by `{command}`.", ""]
    parts += [describe(summary), "",
              "Metrics (means over successful runs): rms_error and final_error are the RMS and "
              "the final value of the tracking error norm |e| (rad); peak_torque max |tau_i| and "
              "rms_torque the RMS of |tau| (N m); parameter_error |P_hat(T) - M(A_hat A^-1) P| "
              "(Eq. 24); recovery_time the median time after the change until |e| stays below "
              "the threshold (s), never_recovered the runs where it does not.", "",
              "## Overall", "", markdown_table(summary["overall"], OVERALL_COLUMNS), "",
              "Mean rank over the robots under each condition:", "",
              markdown_table(*_by_condition_table(summary, spec.conditions)), ""]
    for r in spec.robots:
        for c in spec.conditions:
            rows = [e for e in ranking if e["robot"] == r and e["condition"] == c]
            if rows:
                parts += [f"## {r}, {c}", "", markdown_table(rows, RANK_COLUMNS), ""]
    if summary.get("failures"):
        parts += ["## Failed runs", ""]
        parts += [f"- run {f['run']} ({f['law']}, {f['robot']}, {f['condition']}): "
                  f"{f['status']}" for f in summary["failures"]]
        parts.append("")
    if figures:
        parts += ["## Figures", ""]
        parts += [f"![{cap}](plots/{p.name})" for p, cap in figures]
        parts.append("")
    return "\n".join(parts)


def html_table(rows: list[dict], columns, headers=None) -> str:
    """An HTML table of ``rows`` with ``columns`` (the keys; shown as ``headers``, default the
    keys; cells carry ``data-key``, the header)."""
    from .report_html import _e

    headers = list(columns) if headers is None else list(headers)
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join(
        "<tr>" + "".join(f'<td class="num" data-key="{_e(h)}">{_e(fmt(r.get(c)))}</td>'
                         for c, h in zip(columns, headers)) + "</tr>" for r in rows)
    return f'<table class="ranking"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def report_html(summary: dict, ranking: list[dict], figures, spec: CompareSpec, *,
                command: str | None = None) -> str:
    """report.html: the page of :func:`adaptarm.report_html.build_html` with the overall
    ranking, the ranked table of each robot and condition, the failed runs and the figures."""
    from .report_html import _e, _version, build_html, command_line

    sections = [("Overall ranking", html_table(summary["overall"], OVERALL_COLUMNS)),
                ("Mean rank over the robots under each condition",
                 html_table(*_by_condition_table(summary, spec.conditions)))]
    for r in spec.robots:
        for c in spec.conditions:
            rows = [e for e in ranking if e["robot"] == r and e["condition"] == c]
            if rows:
                sections.append((f"{r}, {c}", html_table(rows, RANK_COLUMNS)))
    if summary.get("failures"):
        sections.append(("Failed runs", "<ul>" + "".join(
            f"<li>run {f['run']} ({_e(f['law'])}, {_e(f['robot'])}, {_e(f['condition'])}): "
            f"{_e(f['status'])}</li>" for f in summary["failures"]) + "</ul>"))
    return build_html(
        title=f"adaptarm compare: {spec.name}", summary=describe(summary), metrics={},
        scenarios={}, gains={}, figures=list(figures), animation=None, version=_version(),
        command=command or command_line(), sections=sections)


__all__ = ["CompareSpec", "Run", "load_suite", "run_compare", "rank", "overall",
           "recovery_time", "failure_kind", "run_compare_chunk", "builtin_suites", "suite_path",
           "CompareError"]
