"""Comparisons of control laws: laws x robots x conditions x seeds on one interface, one table.

A suite file (TOML) holds the laws, robots and conditions as data::

    seeds = 3                      # seeds of a random condition (one with vary or seed_key)
    seed = 0
    recovery_threshold = 0.02      # rad, on the norm of the tracking error (recovery time)
    unstable_error = 1.0           # rad: a finished run whose error norm ever exceeds it failed
    rank_by = ["rms_error", "final_error", "parameter_error", "rms_torque"]   # the default:
                                   # the metrics ranked side by side, each on its own
    tie_tolerance = 0.01           # relative difference of two means that is a tie (1 %)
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
run; the varied inputs as float columns, one per element as in a sweep), ``ranking.parquet``
(per robot, condition, law and metric: :func:`rank`), ``summary.json`` (the units, what each
statistic is, the ranking rows, the overall table of :func:`overall`; its ``by_condition``
rows are ``{"law": name, "mean_rank": {condition: mean rank on the first rank_by metric}}``),
``report.md``, ``report.html`` and ``plots/``.

Statistics: per law, robot, condition and metric the mean, median and standard deviation over
the successful runs (seeds) and the 95 % t interval of the mean; each law's difference to the
cell's best law paired by seed, its 95 % t interval and the two-sided paired t-test
(``scipy.stats.ttest_rel``), which needs :data:`MIN_SEEDS` = 5 paired seeds (fewer: "not
enough seeds", and only the best and its tolerance ties are ranked). Laws tied with the best
of their group (relative difference of the means within ``tie_tolerance``, or p >= 0.05) share
its rank; a deterministic condition (one run per law) is ranked by its values, ties by the
tolerance only.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import AdaptarmError, ScenarioError
from .scenario import SECTIONS, Section, load_scenario, number, plain, read_toml, string
from .sweep import (
    CHUNK_DIR,
    PLAN_WINDOW,
    SweepSpec,
    _flat,
    _validate_vary,
    _windows,
    describe_inputs,
    draw_inputs,
    run_scenario,
)

#: the metrics that can rank laws (lower is better)
RANK_METRICS = (
    "rms_error",
    "final_error",
    "max_error",
    "peak_torque",
    "rms_torque",
    "parameter_error",
    "recovery_time",
)
#: the metrics ranked by default, each on its own
DEFAULT_RANK_BY = ("rms_error", "final_error", "parameter_error", "rms_torque")
#: units of the metrics of a run (parameter_error is a norm over the entries of P, whose units
#: differ from entry to entry: kg m^2, kg m, ...)
UNITS = {
    "rms_error": "rad",
    "final_error": "rad",
    "max_error": "rad",
    "peak_torque": "N m",
    "rms_torque": "N m",
    "parameter_error": "units of P",
    "recovery_time": "s",
}
#: the fewest paired seeds for a test of a difference between two laws
MIN_SEEDS = 5
#: the level of the intervals (1 - ALPHA) and of the paired tests
ALPHA = 0.05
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
    rank_by: tuple[str, ...] = DEFAULT_RANK_BY
    unstable_error: float = 1.0
    chunk_size: int = 6
    worst: int = 3
    source: str | None = None
    name: str = "suite"
    skipped: dict = field(default_factory=dict, compare=False)
    input_columns: tuple[str, ...] = ()
    tie_tolerance: float = 0.01
    random_cells: frozenset = frozenset()

    def fingerprint(self) -> str:
        """Hash of everything that determines the table (not chunk layout or workers)."""
        data = dict(
            runs=[
                [
                    r.law,
                    r.robot,
                    r.condition,
                    r.seed_index,
                    r.seed,
                    r.scenario,
                    r.change_at,
                    r.threshold,
                ]
                for r in self.runs
            ],
            unstable_error=self.unstable_error,
            chunk_size=self.chunk_size,
            input_columns=list(self.input_columns),
        )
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
        raise ScenarioError(
            f'{path}."{key}": must be a dotted scenario key such as '
            f'"plant.delay_samples" (sections: {", ".join(SECTIONS)})'
        )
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
                raise ScenarioError(
                    f"{path}.controller.law: the law comes from [laws]; give a "
                    "robot's changes to one law in robots.<name>.laws.<law>"
                )
            base = _merge(base, {name: part})
    if "robot" not in base:
        raise ScenarioError(
            f"{path}: needs a robot section (robot = {{ model = ... }}) or a base scenario file"
        )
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
    return {"base": base, "gains": gains, "laws": laws, "skip": tuple(skip), "threshold": threshold}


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
        raise ScenarioError(
            f'{path}."{key}": a condition cannot change the law (the law '
            "comes from [laws]; add a law there instead)"
        )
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
    return {"set": fixed, "vary": vary, "seed_key": seed_key, "step": step, "change_at": change_at}


def _unknown(path: str, what: str, name: str, known) -> ScenarioError:
    import difflib

    hint = difflib.get_close_matches(str(name), list(known), n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    return ScenarioError(
        f"{path}: unknown {what} {name!r}{extra}; the suite defines "
        f"{', '.join(map(repr, known)) or 'none'}"
    )


def _load_quiet(scn):
    """``load_scenario`` without its :class:`~adaptarm.errors.DefaultWarning`: a suite's law
    table is partial by design (a robot's gains complete it) and the report lists every gain a
    run used, so a default left to the law is no surprise there."""
    import warnings

    from .errors import DefaultWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DefaultWarning)
        return load_scenario(scn)


def _known_laws() -> tuple[str, ...]:
    from .control.catalogue import LAWS

    return tuple(LAWS)


def suite_path(name: str) -> str:
    """Path of the built-in suite ``name`` (``src/adaptarm/suites/<name>.toml``)."""
    names = builtin_suites()
    if name not in names:
        raise _unknown("--suite", "built-in suite", name, names)
    return str(resources.files(SUITES_PACKAGE) / f"{name}.toml")  # a file of the installed package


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
            raise ScenarioError(
                f"suite must be a path or a table, got {type(path_or_dict).__name__}"
            )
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
    rank_by = sec.take("rank_by", _rank_by, default=DEFAULT_RANK_BY)
    tie_tolerance = sec.take("tie_tolerance", number(nonneg=True), default=0.01)
    if tie_tolerance >= 1.0:
        raise ScenarioError(
            f"suite.tie_tolerance: must be below 1 (a relative difference), got {tie_tolerance:g}"
        )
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
        if isinstance(law, str) and ":" in law:  # a law file (relative to the suite) or module
            from .control.law import resolve_law

            table["law"] = resolve_law(law, folder)
        elif not isinstance(law, str) or (known and law not in known):
            raise ScenarioError(
                f"suite.laws.{lname}: unknown law {law!r}; this adaptarm has "
                f"{', '.join(map(repr, known))} (set enabled = false to keep it listed)"
            )
        laws[lname] = table
    if not laws:
        raise ScenarioError("suite.laws: no law is enabled")
    robots = {r: _read_robot(f"suite.robots.{r}", t, folder) for r, t in robots_raw.items()}
    # a robot's gains replace the keys a law has: a key no law has would be ignored
    law_keys = list(
        dict.fromkeys(k for t in laws_raw.values() for k in t if k not in ("law", "enabled"))
    )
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
    random_cells = set()
    for rname, rob in robots.items():
        for cname, cond in conditions.items():
            random = bool(
                cond["vary"]
                or cond["seed_key"]
                or any(c["vary"] or c["seed_key"] for c in cond["robots"].values())
            )
            if random:
                random_cells.add((rname, cname))
            n_seeds = seeds if random else 1
            cells = {
                lname: _cell(lname, laws[lname], rname, rob, cname, cond, seed)
                for lname in laws
                if lname not in rob["skip"]
            }
            for k in range(n_seeds):
                for lname, (spec, body) in cells.items():
                    runs.append(
                        _make_run(
                            len(runs),
                            lname,
                            rname,
                            cname,
                            k,
                            spec,
                            body,
                            rob["threshold"] or threshold,
                        )
                    )
                    if len(runs) > MAX_RUNS:
                        raise ScenarioError(
                            f"suite: more than {MAX_RUNS} runs; fewer seeds, "
                            "laws, robots or conditions"
                        )
    input_columns = tuple(dict.fromkeys(c for r in runs for c in r.input_values))
    return CompareSpec(
        runs=tuple(runs),
        laws=tuple(laws),
        robots=tuple(robots),
        conditions=tuple(conditions),
        seeds=seeds,
        seed=seed,
        rank_by=rank_by,
        unstable_error=unstable,
        chunk_size=chunk,
        worst=worst,
        source=source,
        name=name,
        skipped=skipped,
        input_columns=input_columns,
        tie_tolerance=float(tie_tolerance),
        random_cells=frozenset(random_cells),
    )


def _rank_by(path, v) -> tuple[str, ...]:
    """``rank_by``: one metric name or a list of them (each ranked on its own)."""
    names = [v] if isinstance(v, str) else v
    if not isinstance(names, (list, tuple)) or not names:
        raise ScenarioError(
            f"{path}: must be a metric name or a non-empty list of them "
            f"({', '.join(map(repr, RANK_METRICS))}), got {v!r}"
        )
    for k, x in enumerate(names):
        _choice(f"{path}[{k}]" if not isinstance(v, str) else path, x, RANK_METRICS)
    if len(set(names)) != len(names):
        raise ScenarioError(f"{path}: names a metric twice: {list(names)!r}")
    return tuple(names)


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
        n = _load_quiet(scn).model().dof
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    for key, val in body["set"].items():
        _set_path(scn, key.split("."), _expand(val, n))
    try:
        base = _load_quiet(scn).to_dict()
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    try:
        vary = tuple(
            _validate_vary(f'suite.conditions.{cname}.vary."{k}"', k, v, base)
            for k, v in body["vary"].items()
        )
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    if body["seed_key"] is not None and _lookup(base, body["seed_key"]) is KeyError:
        raise ScenarioError(
            f"{where}: suite.conditions.{cname}.seed_key: the scenario has no "
            f"key {body['seed_key']!r} (set it in the condition's set)"
        )
    if body["step"] is not None and body["step"]["joint"] > n:
        raise ScenarioError(
            f"{where}: suite.conditions.{cname}.step.joint: must be at most "
            f"{n} (the robot's joints), got {body['step']['joint']}"
        )
    if body["step"] is not None and base["plant"].get("input_scaling_change") is not None:
        raise ScenarioError(
            f"{where}: suite.conditions.{cname}.step: the scenario already has a "
            "plant.input_scaling_change (from the condition's set or the robot); "
            "give one or the other"
        )
    spec = SweepSpec(
        base=base,
        runs=1,
        seed=0,
        vary=vary,
        seed_key=body["seed_key"],
        extra={"where": where, "key": [seed, rname, cname]},
    )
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
        scn = _load_quiet(scn).to_dict()
    except ScenarioError as exc:
        raise ScenarioError(f"{spec.extra['where']} (seed {k}): {exc}") from None
    change_at = body["change_at"]
    duration = float(scn["simulation"]["duration"])
    if change_at is not None and change_at >= duration:
        raise ScenarioError(
            f"{spec.extra['where']}: suite.conditions.{cname}.change_at: must be "
            f"inside the run [0, {duration:g}) s, got {change_at:g}"
        )
    if change_at is None:
        plant = scn["plant"]
        for key in ("input_scaling_change", "payload"):
            if isinstance(plant.get(key), Mapping) and "at" in plant[key]:
                change_at = float(plant[key]["at"])
                break
    values = {
        c: x for v in spec.vary for c, x in zip(v.columns(), _flat(inputs[v.key]), strict=True)
    }
    return Run(
        index=index,
        law=lname,
        robot=rname,
        condition=cname,
        seed_index=k,
        seed=run_seed,
        scenario=scn,
        change_at=change_at,
        threshold=float(threshold),
        inputs=describe_inputs(inputs) if inputs else "",
        input_values=values,
    )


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


SCALARS = (
    "rms_error",
    "final_error",
    "max_error",
    "peak_torque",
    "rms_torque",
    "parameter_error",
    "parameter_error_to_true",
    "recovery_time",
    "change_at",
    "lyapunov_max_increase",
    "duration",
)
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


def run_metrics(
    res, run_change_at: float | None, threshold: float, unstable_error: float
) -> dict[str, Any]:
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
        "rms_error_joints": rms.tolist(),
        "final_error_joints": fin.tolist(),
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
        row["status"] = (
            f"unstable: the tracking error norm reached {row['max_error']:.3g} rad "
            f"(over unstable_error = {unstable_error:g})"
        )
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
        row.update(
            run=r["index"],
            law=r["law"],
            robot=r["robot"],
            condition=r["condition"],
            seed_index=r["seed_index"],
            seed=r["seed"],
            inputs=r["inputs"],
            dof=len(r["scenario"]["plant"]["input_scaling"]),
        )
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

    fields = [
        pa.field("run", pa.int64()),
        pa.field("law", pa.string()),
        pa.field("robot", pa.string()),
        pa.field("condition", pa.string()),
        pa.field("seed_index", pa.int64()),
        pa.field("seed", pa.int64()),
        pa.field("dof", pa.int64()),
    ]
    fields += [pa.field(c, pa.float64()) for c in input_columns]
    fields += [pa.field(c, pa.float64()) for c in SCALARS]
    fields += [pa.field(c, pa.list_(pa.float64())) for c in JOINT_LISTS]
    fields += [
        pa.field(c, pa.string()) for c in ("recovery", "status", "failure", "engine", "inputs")
    ]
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
    return {
        "start": a,
        "stop": b,
        "unstable_error": spec.unstable_error,
        "input_columns": list(spec.input_columns),
        "runs": [
            {
                "index": r.index,
                "law": r.law,
                "robot": r.robot,
                "condition": r.condition,
                "seed_index": r.seed_index,
                "seed": r.seed,
                "scenario": r.scenario,
                "change_at": r.change_at,
                "threshold": r.threshold,
                "inputs": r.inputs,
                "input_values": r.input_values,
            }
            for r in spec.runs[a:b]
        ],
    }


def run_compare(
    spec: CompareSpec,
    out,
    *,
    backend=None,
    resume: bool = False,
    progress: bool = True,
    plots: bool = True,
    command: str | None = None,
    fmt: str = "png",
) -> CompareOutcome:
    """Run (or finish, with ``resume``) a comparison into folder ``out``.

    Chunks of runs are written to ``chunks/`` as they finish (kept for ``--resume``), then
    ``runs.parquet``, ``ranking.parquet``, ``summary.json``, ``report.md``, ``report.html``
    and ``plots/``, all through :func:`adaptarm.io.output_folder` (atomic, recorded in the
    folder's manifest; a failure before any chunk finished leaves no folder). Figures in
    format ``fmt`` (png, svg or pdf).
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
            folder.write_json(
                STATE_FILE,
                {
                    "fingerprint": spec.fingerprint(),
                    "runs": len(spec.runs),
                    "source": spec.source,
                    "name": spec.name,
                },
            )
        folder.ensure_dir(CHUNK_DIR)
        done = {c for c in spec.chunks() if folder.has(_chunk_rel(*c))}
        reused = sum(b - a for a, b in done)
        todo = (c for c in spec.chunks() if c not in done)
        bar = tqdm(
            total=len(spec.runs),
            initial=reused,
            unit="run",
            desc="compare",
            file=sys.stderr,
            disable=not progress,
            dynamic_ncols=True,
        )
        ran = 0
        try:
            with backend:
                for window in _windows(todo, PLAN_WINDOW):
                    payloads = (_payload(spec, a, b) for a, b in window)
                    for res in backend.map_unordered(run_compare_chunk, payloads):
                        table = pa.Table.from_pydict(res["columns"], schema=schema)
                        folder.write_with(
                            _chunk_rel(res["start"], res["stop"]),
                            lambda path, t=table: pq.write_table(t, path),
                        )
                        folder.keep = True
                        ran += res["stop"] - res["start"]
                        bar.update(res["stop"] - res["start"])
        finally:
            bar.close()
        table = pa.concat_tables(
            [pq.read_table(folder.path / _chunk_rel(a, b), schema=schema) for a, b in spec.chunks()]
        )
        ranking = rank(
            table, spec.rank_by, random_cells=spec.random_cells, tie_tolerance=spec.tie_tolerance
        )
        summary = summarize(table, ranking, spec)
        with folder.staged() as stage:
            pq.write_table(table, stage / TABLE)
            pq.write_table(pa.Table.from_pylist(ranking), stage / RANKING)
            write_json(stage / "summary.json", summary)
            figures = compare_figures(table, spec, stage / "plots", fmt=fmt) if plots else []
            (stage / "report.md").write_text(
                report_markdown(summary, ranking, figures, spec, command=command)
            )
            (stage / "report.html").write_text(
                report_html(summary, ranking, figures, spec, command=command)
            )
    return CompareOutcome(
        out=Path(out), runs=len(spec.runs), ran=ran, reused=reused, failed=summary["failed"]
    )


# ------------------------------------------------------------------------ ranking, summary
def _col(table, name):
    return table[name].to_numpy(zero_copy_only=False)


def _metric_values(table, metric: str) -> np.ndarray:
    """A metric's column as ranked: the recovery time of a run that never recovered is the
    rest of the run after the change (censored at the end: the longest it could have been)."""
    x = _col(table, metric).astype(float)
    if metric == "recovery_time":
        never = np.array([v == "never" for v in table["recovery"].to_pylist()])
        rest = _col(table, "duration").astype(float) - _col(table, "change_at").astype(float)
        x = np.where(never, rest, x)
    return x


def describe_values(x) -> dict[str, Any]:
    """n, mean, median, standard deviation (ddof 1) and the 95 % t interval of the mean
    (:func:`scipy.stats.t.interval`) of the finite values ``x``."""
    from scipy import stats

    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    out = {
        "n": n,
        "mean": math.nan,
        "median": math.nan,
        "std": math.nan,
        "ci_low": math.nan,
        "ci_high": math.nan,
    }
    if n == 0:
        return out
    out.update(mean=float(np.mean(x)), median=float(np.median(x)))
    if n > 1:
        sd = float(np.std(x, ddof=1))
        out["std"] = sd
        if sd > 0:
            lo, hi = stats.t.interval(1.0 - ALPHA, n - 1, loc=out["mean"], scale=sd / math.sqrt(n))
        else:
            lo = hi = out["mean"]
        out.update(ci_low=float(lo), ci_high=float(hi))
    return out


def paired_difference(x, y) -> dict[str, Any]:
    """x - y paired element by element (the same seeds; pairs with a non-finite side dropped):
    ``n_pairs``, the mean difference ``diff``, its 95 % t interval and the two-sided p value of
    the paired t-test (:func:`scipy.stats.ttest_rel`; 1 for identical values, 0 for a constant
    non-zero difference; NaN, no test, with fewer than :data:`MIN_SEEDS` pairs)."""
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    d = x - y
    out = {
        "n_pairs": int(d.size),
        "diff": float(np.mean(d)) if d.size else math.nan,
        "diff_ci_low": math.nan,
        "diff_ci_high": math.nan,
        "p_value": math.nan,
    }
    if d.size < 2:
        return out
    if np.all(d == d[0]):  # no spread: the difference is exact
        out.update(
            diff_ci_low=float(d[0]), diff_ci_high=float(d[0]), p_value=1.0 if d[0] == 0 else 0.0
        )
    else:
        res = stats.ttest_rel(x, y)
        ci = res.confidence_interval(1.0 - ALPHA)
        out.update(
            diff_ci_low=float(ci.low), diff_ci_high=float(ci.high), p_value=float(res.pvalue)
        )
    if d.size < MIN_SEEDS:
        out["p_value"] = math.nan
    return out


def _versus(a: dict, ref: dict, random: bool, tol: float) -> tuple[bool | None, str, dict]:
    """Is law ``a`` tied with the law ``ref`` ranked above it (True, False, or None when no
    test is possible)? With the comparison's words and the paired difference a - ref."""
    pair = paired_difference(a["x"], ref["x"])
    if a["failed"] * ref["runs"] > ref["failed"] * a["runs"]:
        return False, "more failed runs", pair
    ma, mr = a["stats"]["mean"], ref["stats"]["mean"]
    if math.isnan(ma) and math.isnan(mr):
        return (
            True,
            "tied: no value on either side (the metric does not apply, or no run succeeded)",
            pair,
        )
    if math.isnan(ma) or math.isnan(mr):
        return False, "no value (no successful run)", pair
    if abs(ma - mr) <= tol * abs(mr):
        return True, f"tied: within tie_tolerance ({tol:g} relative)", pair
    if not random:
        return False, "worse (deterministic condition: one run, no test)", pair
    if pair["n_pairs"] < MIN_SEEDS:
        return None, f"not enough seeds ({pair['n_pairs']} paired, a test needs {MIN_SEEDS})", pair
    if pair["p_value"] >= ALPHA:
        return True, f"indistinguishable (paired t-test, p = {pair['p_value']:.2g})", pair
    return False, f"worse (paired t-test, p = {pair['p_value']:.2g})", pair


def rank(
    table, rank_by=DEFAULT_RANK_BY, *, random_cells=None, tie_tolerance: float = 0.01
) -> list[dict[str, Any]]:
    """Per robot, condition and metric of ``rank_by``, the laws ranked with ties.

    The laws of a cell are ordered by their share of failed runs, then by the mean of the metric
    over their successful runs; the first is the cell's best. Each law is compared with the
    best paired by seed (every law meets the same draws): the mean difference, its 95 % t
    interval and the two-sided p value of the paired t-test (:func:`paired_difference`). Ranks
    come in groups down the order: the first law not yet ranked and every later law tied with
    it share the rank 1 + the number of laws ranked above (1, 1, 3, ...). Tied: the relative
    difference of the means is at most ``tie_tolerance`` (whatever the test says), or, in a
    random condition with at least :data:`MIN_SEEDS` paired seeds, the paired test finds no
    difference at level :data:`ALPHA`. A law with more failed runs is never tied. A
    deterministic condition (one run per law) is ranked by its values, ties by the tolerance
    only. In a random condition with fewer paired seeds no test is possible: the laws not tied
    by the tolerance are not ranked (``rank`` None, comparison "not enough seeds").

    Parameters
    ----------
    table : pyarrow.Table
        runs.parquet.
    rank_by : str or sequence of str
        Metrics of :data:`RANK_METRICS` (lower is better), each ranked on its own. The
        recovery time of a run that never recovered counts as the rest of the run.
    random_cells : collection of (robot, condition), optional
        The cells whose condition is drawn per seed (default: those with more than one seed).
    tie_tolerance : float
        Relative difference of two means below which two laws are tied.

    Returns
    -------
    list of dict
        One per (robot, condition, law, metric): ``robot, condition, law, metric, unit, runs,
        ok, failed, failures, n, mean, median, std, ci_low, ci_high`` (over the successful
        runs), ``best`` (the cell's best law), ``diff, diff_ci_low, diff_ci_high, p_value``
        (paired, to the best), ``rank`` (None: not ranked), ``tied_with_best`` (None: no test
        possible), ``comparison`` (in words) and ``never_recovered``.
    """
    rank_by = (rank_by,) if isinstance(rank_by, str) else tuple(rank_by)
    law, robot, cond = (table[c].to_pylist() for c in ("law", "robot", "condition"))
    status = table["status"].to_pylist()
    failure = table["failure"].to_pylist()
    recovery = table["recovery"].to_pylist()
    seed_index = table["seed_index"].to_pylist()
    vals = {k: _metric_values(table, k) for k in rank_by}
    idx: dict[tuple, list[int]] = {}
    for i, key in enumerate(zip(robot, cond, law, strict=True)):
        idx.setdefault(key, []).append(i)
    out: list[dict[str, Any]] = []
    for r in dict.fromkeys(robot):
        for c in dict.fromkeys(cond):
            laws = [lw for lw in dict.fromkeys(law) if (r, c, lw) in idx]
            if not laws:
                continue
            seeds = sorted({seed_index[i] for lw in laws for i in idx[(r, c, lw)]})
            random = (r, c) in random_cells if random_cells is not None else len(seeds) > 1
            for metric in rank_by:
                group = []
                for lw in laws:
                    rows = idx[(r, c, lw)]
                    by_seed = {seed_index[i]: i for i in rows}
                    x = np.array(
                        [
                            vals[metric][by_seed[k]]
                            if k in by_seed and status[by_seed[k]] == "ok"
                            else math.nan
                            for k in seeds
                        ]
                    )
                    kinds: dict[str, int] = {}
                    for i in rows:
                        if failure[i]:
                            kinds[failure[i]] = kinds.get(failure[i], 0) + 1
                    ok = sum(status[i] == "ok" for i in rows)
                    group.append(
                        {
                            "law": lw,
                            "x": x,
                            "runs": len(rows),
                            "ok": ok,
                            "failed": len(rows) - ok,
                            "stats": describe_values(x),
                            "failures": ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())),
                            "never": sum(
                                1 for i in rows if status[i] == "ok" and recovery[i] == "never"
                            ),
                        }
                    )
                group.sort(
                    key=lambda e: (
                        e["failed"] / e["runs"],
                        math.inf if math.isnan(e["stats"]["mean"]) else e["stats"]["mean"],
                    )
                )
                best = group[0]
                for e in group:
                    e["tied"], e["comparison"], e["pair"] = (
                        (True, "best", {**paired_difference(e["x"], e["x"]), "p_value": math.nan})
                        if e is best
                        else _versus(e, best, random, tie_tolerance)
                    )
                if any(e["tied"] is None for e in group):  # no test possible below the best
                    for e in group:
                        e["rank"] = 1 if e["tied"] else None
                else:  # ranks in groups down the order (competition ranking: 1, 1, 3, ...)
                    todo, above = list(group), 0
                    while todo:
                        ref = todo[0]
                        members = [ref] + [
                            e
                            for e in todo[1:]
                            if (
                                e["tied"]
                                if ref is best
                                else _versus(e, ref, random, tie_tolerance)[0]
                            )
                        ]
                        for e in members:
                            e["rank"] = above + 1
                        above += len(members)
                        todo = [e for e in todo if all(e is not m for m in members)]
                for e in group:
                    out.append(
                        {
                            "robot": r,
                            "condition": c,
                            "law": e["law"],
                            "metric": metric,
                            "unit": UNITS[metric],
                            "runs": e["runs"],
                            "ok": e["ok"],
                            "failed": e["failed"],
                            "failures": e["failures"],
                            **e["stats"],
                            "best": best["law"],
                            **{
                                k: e["pair"][k]
                                for k in ("diff", "diff_ci_low", "diff_ci_high", "p_value")
                            },
                            "rank": e["rank"],
                            "tied_with_best": e["tied"],
                            "comparison": e["comparison"],
                            "never_recovered": e["never"] if metric == "recovery_time" else 0,
                        }
                    )
    return out


def _ranked(ranking, metric: str) -> list[dict[str, Any]]:
    """The rows of ``metric`` in the cells where every law is ranked (no "not enough
    seeds")."""
    open_cells = {
        (e["robot"], e["condition"]) for e in ranking if e["metric"] == metric and e["rank"] is None
    }
    return [
        e
        for e in ranking
        if e["metric"] == metric and (e["robot"], e["condition"]) not in open_cells
    ]


def overall(ranking: list[dict[str, Any]], table, rank_by=DEFAULT_RANK_BY) -> list[dict[str, Any]]:
    """Per law over every robot and condition: ``cells``, ``runs`` and ``failed`` runs, and
    for each metric ``<metric>_mean_rank`` (the mean rank over the cells where every law is
    ranked), ``<metric>_wins`` (those cells at rank 1, ties included) and ``<metric>_median``
    (the median over the law's successful runs, every robot and condition); best mean rank on
    the first metric first."""
    rank_by = (rank_by,) if isinstance(rank_by, str) else tuple(rank_by)
    laws = list(dict.fromkeys(e["law"] for e in ranking))
    ok = np.array([s == "ok" for s in table["status"].to_pylist()], bool)
    law_col = np.array(table["law"].to_pylist(), dtype=object)
    values = {m: _metric_values(table, m) for m in rank_by}
    ranked = {m: _ranked(ranking, m) for m in rank_by}
    out = []
    for lw in laws:
        first = [e for e in ranking if e["law"] == lw and e["metric"] == rank_by[0]]
        row: dict[str, Any] = {
            "law": lw,
            "cells": len(first),
            "runs": sum(e["runs"] for e in first),
            "failed": sum(e["failed"] for e in first),
        }
        for m in rank_by:
            ranks = [e["rank"] for e in ranked[m] if e["law"] == lw]
            x = values[m][ok & (law_col == lw)]
            x = x[np.isfinite(x)]
            row[f"{m}_mean_rank"] = float(np.mean(ranks)) if ranks else math.nan
            row[f"{m}_wins"] = sum(k == 1 for k in ranks)
            row[f"{m}_median"] = float(np.median(x)) if x.size else math.nan
        out.append(row)
    key = f"{rank_by[0]}_mean_rank"
    out.sort(key=lambda e: (math.inf if math.isnan(e[key]) else e[key], e["failed"]))
    return out


def overall_columns(rank_by) -> tuple[list[str], list[str]]:
    """The columns of the overall table and their headers (saying what they aggregate)."""
    cols, heads = ["law", "cells", "runs", "failed"], ["law", "cells", "runs", "failed runs"]
    for m in rank_by:
        cols += [f"{m}_mean_rank", f"{m}_wins", f"{m}_median"]
        heads += [
            f"{m}: mean rank over ranked cells",
            f"{m}: ranked cells at rank 1",
            f"{m}: median over runs ({UNITS[m]})",
        ]
    return cols, heads


def by_condition(ranking: list[dict[str, Any]], overall_rows, metric: str) -> list[dict[str, Any]]:
    """Per law (in the order of :func:`overall`), its mean rank on ``metric`` over the robots
    under each condition (over the cells where every law is ranked; NaN where none is):
    ``{"law": name, "mean_rank": {condition: mean rank}}`` (the conditions in a table of their
    own, so that no condition name meets a field name)."""
    conds = list(dict.fromkeys(e["condition"] for e in ranking))
    ranked = _ranked(ranking, metric)
    out = []
    for o in overall_rows:
        ranks = {}
        for c in conds:
            r = [e["rank"] for e in ranked if e["law"] == o["law"] and e["condition"] == c]
            ranks[c] = float(np.mean(r)) if r else math.nan
        out.append({"law": o["law"], "mean_rank": ranks})
    return out


def _by_condition_table(summary: dict, conditions) -> tuple[list[dict], list, list[str]]:
    """The rows, column keys and headers of the table of :func:`by_condition` (a law column,
    then one per condition; the condition columns keyed apart from ``law``)."""
    rows = [
        {"law": row["law"], **{("condition", c): v for c, v in row["mean_rank"].items()}}
        for row in summary["by_condition"]
    ]
    return rows, ["law", *(("condition", c) for c in conditions)], ["law", *conditions]


#: what the statistics of summary.json and the reports are
STATISTICS = {
    "mean, median, std": "over the successful runs (seeds) of a law, robot and condition "
    "(std with ddof 1)",
    "ci_low, ci_high": "95 % t interval of that mean (scipy.stats.t)",
    "diff, diff_ci_low, diff_ci_high": "mean difference to the best law of the cell, paired by "
    "seed, and its 95 % t interval",
    "p_value": "two-sided paired t-test of that difference (scipy.stats.ttest_rel); none in a "
    f"deterministic condition (one run per law); a test needs {MIN_SEEDS} paired "
    "seeds",
    "rank": "1 + the laws ranked above; laws tied with the best of their group share its rank "
    "(tied: relative difference of the means within tie_tolerance, or p >= 0.05)",
    "mean_rank": "mean rank over the cells where every law is ranked",
    "median": "median over the successful runs of every robot and condition",
}


def summarize(table, ranking, spec: CompareSpec) -> dict[str, Any]:
    """summary.json: counts, the laws, robots and conditions (and the ones skipped), the
    settings, the units of the metrics, what each statistic is, the overall ranking, the
    ranking per robot, condition, law and metric, and the worst runs by the first
    ``rank_by``."""
    from .analysis.metrics import _clean

    status = table["status"].to_pylist()
    ok = np.array([s == "ok" for s in status])
    worst = worst_runs(table, spec.rank_by[0], spec.worst)
    rows = overall(ranking, table, spec.rank_by)
    failures = [
        {"run": int(r), "law": lw, "robot": ro, "condition": c, "status": s}
        for r, lw, ro, c, s in zip(
            table["run"].to_pylist(),
            table["law"].to_pylist(),
            table["robot"].to_pylist(),
            table["condition"].to_pylist(),
            status,
            strict=True,
        )
        if s != "ok"
    ]
    return _clean(
        {
            "name": spec.name,
            "runs": int(table.num_rows),
            "ok": int(ok.sum()),
            "failed": int((~ok).sum()),
            "seed": spec.seed,
            "seeds": spec.seeds,
            "rank_by": list(spec.rank_by),
            "tie_tolerance": spec.tie_tolerance,
            "min_seeds": MIN_SEEDS,
            "alpha": ALPHA,
            "laws": list(spec.laws),
            "robots": list(spec.robots),
            "conditions": list(spec.conditions),
            "skipped": spec.skipped,
            "unstable_error": spec.unstable_error,
            "recovery_threshold": sorted({r.threshold for r in spec.runs}),
            "units": {
                **{m: UNITS[m] for m in RANK_METRICS},
                "unstable_error": "rad",
                "recovery_threshold": "rad",
            },
            "statistics": STATISTICS,
            "overall": rows,
            "by_condition": by_condition(ranking, rows, spec.rank_by[0]),
            "ranking": ranking,
            "worst_runs": worst,
            "failures": failures[:50],
        }
    )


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


def compare_figures(
    table, spec: CompareSpec, folder: Path, *, fmt: str = "png"
) -> list[tuple[Path, str]]:
    """Box plots of the RMS error (and of ``rank_by``) per law, one panel per robot and
    condition; the worst runs' error norms over time (re-run with every signal kept), with
    the look of :mod:`adaptarm.style`, in format ``fmt`` (:data:`adaptarm.style.FORMATS`)."""
    from . import style as S
    from .runner import simulate

    S.check_format(fmt)
    folder.mkdir(parents=True, exist_ok=True)
    out: list[tuple[Path, str]] = []
    ok = np.array([s == "ok" for s in table["status"].to_pylist()])
    law, robot, cond = (
        np.array(table[c].to_pylist(), dtype=object) for c in ("law", "robot", "condition")
    )
    metrics = list(dict.fromkeys(["rms_error", *spec.rank_by]))
    longest = max((len(_text(lw)) for lw in spec.laws), default=4)
    with S.context():
        for metric in metrics:
            x = _metric_values(table, metric)
            nr, nc = len(spec.robots), len(spec.conditions)
            panel_w = max(2.6, 0.42 * len(spec.laws) + 0.8)
            bottom = 0.35 + 0.075 * longest  # room for the rotated law names
            fig, axes = S.figure(
                nr,
                nc,
                width=panel_w * nc + 0.35 * (nc - 1) + 1.5,
                row_height=2.8,
                sharey="row",
                xlabels_every_row=True,
                title=f"{metric} per law (successful runs), rows robots, columns conditions",
                margin={
                    "left": 1.25,
                    "wspace": 0.35,
                    "bottom": bottom,
                    "title": 0.85,
                    "hspace_labels": bottom + 0.3,
                },
            )
            for i, r in enumerate(spec.robots):
                for j, c in enumerate(spec.conditions):
                    ax = axes[i, j]
                    data, labels = [], []
                    for lw in spec.laws:
                        sel = ok & (law == lw) & (robot == r) & (cond == c) & np.isfinite(x)
                        data.append(x[sel] if sel.any() else np.array([np.nan]))
                        labels.append(_text(lw))
                    ax.boxplot(data, showfliers=True)
                    ax.set_xticks(
                        range(1, len(labels) + 1),
                        labels,
                        rotation=60,
                        ha="right",
                        rotation_mode="anchor",
                    )
                    finite = np.concatenate([d[np.isfinite(d)] for d in data])
                    if finite.size and np.all(finite > 0):
                        S.log_axis(ax)
                    if i == 0:
                        ax.set_title(_text(c))
                    if j == 0:
                        ax.set_ylabel(f"{_text(r)}\n{metric} [{UNITS[metric]}]")
            path = S.save(fig, folder / f"box_{metric}", fmt)
            out.append((path, f"{metric} per law, robot and condition (box plots over seeds)"))
        worst = worst_runs(table, spec.rank_by[0], 1 if spec.worst else 0)
        if worst:
            fig, axes = S.figure(
                1,
                1,
                width=8.5,
                row_height=3.4,
                title=f"each law's worst run by {spec.rank_by[0]}: tracking error norm",
            )
            ax = axes[0, 0]
            for run_i in worst:
                run = spec.runs[run_i]
                try:
                    res = simulate(run.scenario)
                except AdaptarmError:
                    continue
                (line,) = S.plot(
                    ax,
                    res.t,
                    np.linalg.norm(res.e, axis=1) + 1e-16,
                    label=_text(f"run {run_i}: {run.law}, {run.robot}, {run.condition}"),
                )
                events = S.run_events(res)
                if run.change_at is not None:
                    ax.axhline(
                        run.threshold,
                        color=line.get_color(),
                        ls="--",
                        lw=0.9,
                        label="recovery threshold",
                    )
                    events = [e for e in events if e.kind != "payload"]
                    ax.axvline(
                        run.change_at,
                        color=line.get_color(),
                        ls=":",
                        lw=1.4,
                        label=f"the change, t = {run.change_at:g} s",
                    )
                S.mark_events(ax, events)
                ax.set_xlim(res.t[0], res.t[-1])
            S.log_axis(ax)
            ax.set_xlabel("t [s]")
            ax.set_ylabel("|e| [rad]")
            ax.legend(loc="best", fontsize=8)
            path = S.save(fig, folder / "worst_runs", fmt)
            out.append((path, "each law's worst run: tracking error norm over time"))
    return out


# ---------------------------------------------------------------------------------- report
def fmt(x) -> str:
    """A number for the tables: 3 significant digits, ``-`` for NaN or None."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "-" if math.isnan(x) else f"{x:.3g}"
    return str(x)


def _interval(lo, hi) -> str:
    return (
        "-"
        if lo is None or hi is None or math.isnan(lo) or math.isnan(hi)
        else f"[{fmt(lo)}, {fmt(hi)}]"
    )


def cell_rows(ranking: list[dict], robot: str, condition: str, metric: str) -> list[dict]:
    """The rows of one robot, condition and metric for the report tables (intervals as
    text, best first)."""
    rows = [
        dict(e)
        for e in ranking
        if e["robot"] == robot and e["condition"] == condition and e["metric"] == metric
    ]
    for e in rows:
        e["ci"] = _interval(e["ci_low"], e["ci_high"])
        e["diff_ci"] = _interval(e["diff_ci_low"], e["diff_ci_high"])
        e["p"] = fmt(e["p_value"]) if e["p_value"] is not None else "-"
    return rows


RANK_COLUMNS = (
    "rank",
    "law",
    "n",
    "failed",
    "mean",
    "ci",
    "median",
    "std",
    "diff",
    "diff_ci",
    "p",
    "tied_with_best",
    "comparison",
)


def rank_headers(metric: str) -> list[str]:
    """The headers of :data:`RANK_COLUMNS` for ``metric``, with its unit."""
    u = UNITS[metric]
    return [
        "rank",
        "law",
        "n (seeds)",
        "failed runs",
        f"mean ({u})",
        f"95 % CI of the mean ({u})",
        f"median ({u})",
        f"std ({u})",
        f"paired diff to best ({u})",
        f"95 % CI of the diff ({u})",
        "p (paired t-test)",
        "tied with best",
        "comparison",
    ]


def markdown_table(rows: list[dict], columns, headers=None) -> str:
    """A Markdown table of ``rows`` (dicts) with ``columns`` (the keys; shown as ``headers``,
    default the keys)."""
    headers = list(columns) if headers is None else list(headers)
    lines = [
        "| " + " | ".join(map(str, headers)) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |")
    return "\n".join(lines)


def describe(summary: dict) -> str:
    """One paragraph: what ran and how it is ranked."""
    sk = summary.get("skipped") or {}
    skipped = "; ".join(f"{k} not enabled: {', '.join(v)}" for k, v in sk.items() if v)
    return (
        f"{summary['runs']} runs ({summary['ok']} ok, {summary['failed']} failed): laws "
        f"{', '.join(summary['laws'])} on robots {', '.join(summary['robots'])} under "
        f"conditions {', '.join(summary['conditions'])}; {summary['seeds']} seed(s) for a "
        f"random condition, seed {summary['seed']}. Per robot, condition and metric "
        f"({', '.join(summary['rank_by'])}, each ranked on its own) the laws are ordered "
        "by fewest failed runs, then by the mean over the successful runs, and compared with "
        "the best paired by seed (every law meets the same draws): a paired t-test "
        f"(scipy.stats.ttest_rel) with at least {summary['min_seeds']} seeds, 95 % t "
        "intervals. Laws tied with the best of their group share its rank: within "
        f"tie_tolerance = {summary['tie_tolerance']:g} (relative difference of the means) "
        f"or p >= {summary['alpha']:g}; a deterministic condition runs once, ranked by its "
        f"values with the tolerance; with fewer than {summary['min_seeds']} seeds only the "
        'best and its tolerance ties are ranked ("not enough seeds").'
        + (f" ({skipped}.)" if skipped else "")
    )


METRIC_NOTES = (
    "Metrics of a run: rms_error and final_error are the RMS over the run and the final value "
    "of the tracking error norm |e| (rad); rms_torque the RMS of |tau| and peak_torque max "
    "|tau_i| (N m); parameter_error |P_hat(T) - M(A_hat A^-1) P| (Eq. 24; units of P, which "
    "differ from entry to entry); recovery_time the time after the change until |e| stays "
    "below the threshold (s; a run that never recovers counts as the rest of the run)."
)


def _cells(spec: CompareSpec, ranking):
    have = {(e["robot"], e["condition"]) for e in ranking}
    return [(r, c) for r in spec.robots for c in spec.conditions if (r, c) in have]


def report_markdown(
    summary: dict, ranking: list[dict], figures, spec: CompareSpec, *, command: str | None = None
) -> str:
    """report.md: the overall ranking, per robot and condition each metric's laws with their
    statistics and ranks, failures."""
    parts = [f"# adaptarm compare: {spec.name}", ""]
    if command:
        parts += [f"Made by `{command}`.", ""]
    parts += [
        describe(summary),
        "",
        METRIC_NOTES,
        "",
        "## Overall",
        "",
        markdown_table(summary["overall"], *overall_columns(spec.rank_by)),
        "",
        f"Mean rank on {spec.rank_by[0]} over the robots under each condition (cells "
        "where every law is ranked):",
        "",
        markdown_table(*_by_condition_table(summary, spec.conditions)),
        "",
    ]
    for r, c in _cells(spec, ranking):
        parts += [f"## {r}, {c}", ""]
        for m in spec.rank_by:
            parts += [
                f"### {m} ({UNITS[m]})",
                "",
                markdown_table(cell_rows(ranking, r, c, m), RANK_COLUMNS, rank_headers(m)),
                "",
            ]
    if summary.get("failures"):
        parts += ["## Failed runs", ""]
        parts += [
            f"- run {f['run']} ({f['law']}, {f['robot']}, {f['condition']}): {f['status']}"
            for f in summary["failures"]
        ]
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
        "<tr>"
        + "".join(
            f'<td class="num" data-key="{_e(h)}">{_e(fmt(r.get(c)))}</td>'
            for c, h in zip(columns, headers, strict=True)
        )
        + "</tr>"
        for r in rows
    )
    return f'<table class="ranking"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def report_html(
    summary: dict, ranking: list[dict], figures, spec: CompareSpec, *, command: str | None = None
) -> str:
    """report.html: the page of :func:`adaptarm.report_html.build_html` with the overall
    ranking, per robot and condition each metric's ranked laws with their statistics, the
    failed runs and the figures."""
    from .report_html import _e, _version, build_html, command_line

    sections = [
        (
            "Overall ranking",
            f"<p>{_e(METRIC_NOTES)}</p>"
            + html_table(summary["overall"], *overall_columns(spec.rank_by)),
        ),
        (
            f"Mean rank on {spec.rank_by[0]} over the robots under each condition",
            html_table(*_by_condition_table(summary, spec.conditions)),
        ),
    ]
    for r, c in _cells(spec, ranking):
        sections.append(
            (
                f"{r}, {c}",
                "".join(
                    f"<h3>{_e(m)} ({_e(UNITS[m])})</h3>"
                    + html_table(cell_rows(ranking, r, c, m), RANK_COLUMNS, rank_headers(m))
                    for m in spec.rank_by
                ),
            )
        )
    if summary.get("failures"):
        sections.append(
            (
                "Failed runs",
                "<ul>"
                + "".join(
                    f"<li>run {f['run']} ({_e(f['law'])}, {_e(f['robot'])}, {_e(f['condition'])}): "
                    f"{_e(f['status'])}</li>"
                    for f in summary["failures"]
                )
                + "</ul>",
            )
        )
    return build_html(
        title=f"adaptarm compare: {spec.name}",
        summary=describe(summary),
        metrics={},
        scenarios={},
        gains={},
        figures=list(figures),
        animation=None,
        version=_version(),
        command=command or command_line(),
        sections=sections,
    )


__all__ = [
    "CompareSpec",
    "Run",
    "load_suite",
    "run_compare",
    "rank",
    "overall",
    "paired_difference",
    "describe_values",
    "DEFAULT_RANK_BY",
    "UNITS",
    "recovery_time",
    "failure_kind",
    "run_compare_chunk",
    "builtin_suites",
    "suite_path",
    "CompareError",
]
