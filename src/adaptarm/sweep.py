"""Monte Carlo and grid studies: a base scenario, distributions or grids over numeric keys,
N runs, one row per run in ``runs.parquet``.

A sweep file::

    base = "paper.toml"                    # relative to this file; or an inline [scenario] table
    runs = 10000
    seed = 0
    [set]                                  # fixed changes to the base, same for every run
    "simulation.mode" = "sampled"
    [vary]
    "plant.input_scaling" = { uniform = [0.3, 1.5] }                    # each element drawn
    "controller.initial_parameters" = { scale_uniform = [0.5, 1.5] }   # times the base value
    "controller.gamma" = { loguniform = [0.1, 10.0] }
    "controller.K" = { grid = [[10.0, 10.0], [20.0, 20.0]] }           # cycled through

Distributions: ``uniform``, ``loguniform``, ``normal = [mean, std]``, ``scale_uniform``,
``scale_loguniform`` (times the base value), ``grid`` (run i takes entry i mod len) and
``choice`` (one entry drawn). A drawn value has the shape of the base value (a scalar for a
scalar, one draw per element of a list). Setting ``"simulation.mode"`` in ``[set]`` drops the
base's keys that apply only to the other mode (``rtol`` ... or ``rate_hz`` ...). A run whose
draw makes an invalid scenario is recorded as failed (its ``status`` says why); if run 0 does,
the sweep is refused with its drawn inputs. Limits: ``runs`` at most 1e7, at most 1e5 chunks.

Reproducibility: run i draws its inputs from ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(i,)))``, keys in file order, so the table depends on (file, seed) only, never on the
number or kind of workers. Runs are grouped in fixed chunks of ``chunk_size`` (default 100);
each finished chunk is written atomically to ``DIR/chunks/`` and ``--resume`` runs only the
chunks that are missing.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import itertools
import json
import math
import os
import sys
import threading
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import AdaptarmError, ScenarioError
from .scenario import (
    CONTINUOUS_KEYS,
    SAMPLED_KEYS,
    Section,
    load_scenario,
    number,
    plain,
    read_toml,
    string,
)
from .scenario import SECTIONS as _SECTIONS

DISTRIBUTIONS = (
    "uniform",
    "loguniform",
    "normal",
    "scale_uniform",
    "scale_loguniform",
    "grid",
    "choice",
)
#: limits checked before anything is drawn or allocated (a run is a table row; a chunk is a file
#: and one worker task; the worst runs are simulated again for the figures)
MAX_RUNS = 10_000_000
MAX_CHUNKS = 100_000
MAX_CHUNK_SIZE = 100_000
MAX_WORST = 50
#: chunks handed at a time to a backend that takes them all at once (``lazy`` backends take
#: them one by one as they go): the draws of only these are held in memory
PLAN_WINDOW = 64
STATE_FILE = "sweep.json"
CHUNK_DIR = "chunks"
TABLE = "runs.parquet"


class SweepError(AdaptarmError):
    """A sweep cannot run or resume (output folder state, interrupted worker, ...)."""


# --------------------------------------------------------------------------------- the spec
@dataclass(frozen=True)
class Vary:
    """One varied key: dotted path into the scenario, distribution name and its arguments."""

    key: str
    dist: str
    args: Any
    shape: tuple[int, ...]

    def columns(self) -> list[str]:
        """Table column names of this key: ``key`` or ``key_1``, ``key_1_2``, ... per element."""
        if not self.shape:
            return [self.key]
        return [
            self.key + "_" + "_".join(str(i + 1) for i in idx) for idx in np.ndindex(*self.shape)
        ]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario (all defaults filled), runs, seed, varied keys."""

    base: dict[str, Any]
    runs: int
    seed: int
    vary: tuple[Vary, ...]
    chunk_size: int = 100
    seed_key: str | None = None
    worst: int = 3
    source: str | None = None
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def input_columns(self) -> list[str]:
        return [c for v in self.vary for c in v.columns()]

    def fingerprint(self) -> str:
        """Hash of everything that determines the table (not chunk layout or workers)."""
        data = dict(
            base=self.base,
            runs=self.runs,
            seed=self.seed,
            chunk_size=self.chunk_size,
            seed_key=self.seed_key,
            vary=[[v.key, v.dist, v.args, list(v.shape)] for v in self.vary],
        )
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def chunks(self) -> Iterator[tuple[int, int]]:
        """Fixed (start, stop) run ranges of ``chunk_size`` runs (independent of workers),
        generated one at a time."""
        return (
            (a, min(a + self.chunk_size, self.runs)) for a in range(0, self.runs, self.chunk_size)
        )


def _get(d: Mapping, path: list[str]):
    for k in path:
        if not isinstance(d, Mapping) or k not in d:
            return KeyError
        d = d[k]
    return d


def _set(d: dict, path: list[str], value) -> None:
    for i, k in enumerate(path[:-1]):
        d = d.setdefault(k, {})
        if not isinstance(d, dict):  # (a [set] key through a value: one line, no TypeError)
            raise ScenarioError(f"{'.'.join(path)}: {'.'.join(path[: i + 1])} is not a table")
    d[path[-1]] = value


def _numeric_shape(path: str, value) -> tuple[int, ...]:
    arr = np.asarray(value, dtype=object)
    if (
        arr.dtype == object
        and arr.size
        and not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in arr.reshape(-1)
        )
    ):
        raise ScenarioError(f"{path}: the base value {value!r} is not numeric")
    return tuple(arr.shape)


def _validate_vary(path: str, key: str, spec, base: dict) -> Vary:
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise ScenarioError(
            f"{path}: must be a table with one distribution ({', '.join(DISTRIBUTIONS)})"
        )
    ((dist, args),) = spec.items()
    kpath = f"{path}.{dist}"
    if dist not in DISTRIBUTIONS:
        import difflib

        hint = difflib.get_close_matches(str(dist), DISTRIBUTIONS, n=1)
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise ScenarioError(f"{kpath}: unknown distribution{extra}")
    base_val = _get(base, key.split("."))
    if base_val is KeyError:
        raise ScenarioError(f"{path}: the base scenario has no key {key!r}")
    if dist in ("grid", "choice"):
        if not isinstance(args, list) or not args:
            raise ScenarioError(f"{kpath}: must be a non-empty list of values")
        shapes = {_numeric_shape(f"{kpath}[{i}]", a) for i, a in enumerate(args)}
        if len(shapes) != 1:
            raise ScenarioError(f"{kpath}: all entries must have the same shape")
        return Vary(key, dist, args, shapes.pop())
    if base_val is None:
        raise ScenarioError(f"{path}: the base scenario gives {key} no value to take a shape from")
    shape = _numeric_shape(path, base_val)
    if not (isinstance(args, list) and len(args) == 2):
        raise ScenarioError(f"{kpath}: must be a list of two numbers")
    lo, hi = (number()(f"{kpath}[{i}]", a) for i, a in enumerate(args))
    if dist == "normal":
        if hi < 0:
            raise ScenarioError(f"{kpath}[1]: the standard deviation must not be negative")
    elif lo > hi:
        raise ScenarioError(f"{kpath}: lower bound {lo} exceeds upper bound {hi}")
    if dist in ("loguniform", "scale_loguniform") and lo <= 0:
        raise ScenarioError(f"{kpath}[0]: must be positive for a log-uniform distribution")
    return Vary(key, dist, [lo, hi], shape)


def load_sweep(path_or_dict, *, source: str | None = None) -> SweepSpec:
    """Read and validate a sweep (TOML path or dict); ScenarioError names the key at fault."""
    if isinstance(path_or_dict, (str, os.PathLike)):
        source = os.fspath(path_or_dict)
        raw = read_toml(path_or_dict, "sweep file")
    else:
        if not isinstance(path_or_dict, Mapping):
            raise ScenarioError(
                f"sweep must be a path or a table, got {type(path_or_dict).__name__}"
            )
        raw = plain(path_or_dict, "sweep")
    sec = Section(raw, "sweep")
    if sec.has("base") and sec.has("scenario"):
        raise ScenarioError("sweep: give either base or [scenario], not both")
    if sec.has("scenario"):
        base_raw = sec.take("scenario", lambda p, v: v)
        if not isinstance(base_raw, Mapping):
            raise ScenarioError("sweep.scenario: must be a table")
        base_src = None
    else:
        base_file = sec.take("base", string)
        folder = Path(source).parent if source else Path.cwd()
        base_src = str(folder / base_file)
        base_raw = read_toml(base_src, "scenario file")
    fixed = sec.take("set", lambda p, v: v, default={})
    if not isinstance(fixed, Mapping):
        raise ScenarioError('sweep.set: must be a table of "section.key" = value')
    base_raw = copy.deepcopy(dict(base_raw))
    for key, val in fixed.items():
        parts = str(key).split(".")
        if len(parts) < 2 or parts[0] not in base_raw and parts[0] not in _SECTIONS:
            raise ScenarioError(
                f'sweep.set."{key}": must be a dotted scenario key such as "simulation.mode"'
            )
        _set(base_raw, parts, val)
    mode = fixed.get("simulation.mode")
    if isinstance(base_raw.get("simulation"), dict) and mode in ("continuous", "sampled"):
        # a new mode drops the base's keys of the other mode (rtol means nothing when sampled)
        for k in SAMPLED_KEYS if mode == "continuous" else CONTINUOUS_KEYS:
            if f"simulation.{k}" not in fixed:
                base_raw["simulation"].pop(k, None)
    try:  # a law file's path is relative to the base scenario's file (or to the sweep's)
        from .scenario import validate

        base = validate(base_raw, base_src or source).to_dict()
    except ScenarioError as exc:
        raise ScenarioError(f"sweep base scenario: {exc}") from None
    runs = sec.take("runs", number(positive=True, integer=True))
    if runs > MAX_RUNS:
        raise ScenarioError(f"sweep.runs: must be at most {MAX_RUNS:.0e}, got {runs:.3g}")
    seed = sec.take("seed", number(nonneg=True, integer=True), default=0)
    chunk = sec.take("chunk_size", number(positive=True, integer=True), default=100)
    if chunk > MAX_CHUNK_SIZE:
        raise ScenarioError(f"sweep.chunk_size: must be at most {MAX_CHUNK_SIZE}, got {chunk:.3g}")
    if -(-runs // chunk) > MAX_CHUNKS:
        raise ScenarioError(
            f"sweep.chunk_size: {runs} runs in chunks of {chunk} make {-(-runs // chunk)} chunk "
            f"files, over the limit of {MAX_CHUNKS}; raise chunk_size"
        )
    worst = sec.take("worst", number(nonneg=True, integer=True), default=3)
    if worst > MAX_WORST:
        raise ScenarioError(f"sweep.worst: must be at most {MAX_WORST}, got {worst}")
    seed_key = sec.take("seed_key", string, default=None)
    vary_raw = sec.take("vary", lambda p, v: v, default={})
    if not isinstance(vary_raw, Mapping):
        raise ScenarioError("sweep.vary: must be a table of key = {distribution = ...}")
    sec.finish()
    vary = tuple(_validate_vary(f'sweep.vary."{k}"', k, v, base) for k, v in vary_raw.items())
    if seed_key is not None and _get(base, seed_key.split(".")) is KeyError:
        raise ScenarioError(f"sweep.seed_key: the base scenario has no key {seed_key!r}")
    spec = SweepSpec(
        base=base,
        runs=runs,
        seed=seed,
        vary=vary,
        chunk_size=chunk,
        seed_key=seed_key,
        worst=worst,
        source=source,
        extra={"base_file": base_src},
    )
    # every varied key must give a valid scenario: check the first run now, not 10,000 later
    run_seed, inputs = draw_inputs(spec, 0)
    try:
        load_scenario(run_scenario(spec, run_seed, inputs))
    except ScenarioError as exc:
        raise ScenarioError(
            f"sweep: run 0 ({describe_inputs(inputs)}) is not a valid scenario: {exc}; check "
            f"the ranges in [vary]"
        ) from None
    return spec


def describe_inputs(inputs: Mapping[str, Any]) -> str:
    """``key = value, ...`` of a run's drawn inputs, numbers to 4 significant digits."""

    def fmt(v):
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return f"{v:.4g}" if isinstance(v, float) else repr(v)

    return ", ".join(f"{k} = {fmt(v)}" for k, v in inputs.items()) or "no varied inputs"


# ------------------------------------------------------------------------------ the draws
def run_rng(seed: int, run: int) -> np.random.Generator:
    """Run ``run``'s generator: SeedSequence(seed) spawned at index ``run`` (worker-free)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run,)))


def draw_inputs(spec: SweepSpec, run: int) -> tuple[int, dict[str, Any]]:
    """(run seed, {key: value}) of run ``run``: values are floats or nested lists of floats."""
    ss = np.random.SeedSequence(spec.seed, spawn_key=(run,))
    rng = np.random.default_rng(ss)
    run_seed = int(ss.generate_state(1, np.uint32)[0])
    out: dict[str, Any] = {}
    for v in spec.vary:
        if v.dist == "grid":
            val = np.asarray(v.args[run % len(v.args)], dtype=float)
        elif v.dist == "choice":
            val = np.asarray(v.args[int(rng.integers(len(v.args)))], dtype=float)
        else:
            lo, hi = v.args
            if v.dist in ("uniform", "scale_uniform"):
                val = rng.uniform(lo, hi, size=v.shape)
            elif v.dist in ("loguniform", "scale_loguniform"):
                val = np.exp(rng.uniform(math.log(lo), math.log(hi), size=v.shape))
            else:
                val = rng.normal(lo, hi, size=v.shape)
            if v.dist.startswith("scale_"):
                val = np.asarray(_get(spec.base, v.key.split(".")), dtype=float) * val
        out[v.key] = val.tolist() if val.ndim else float(val)
    return run_seed, out


def run_scenario(spec: SweepSpec, run_seed: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario dict of one run: the base with the run's inputs (and seed) put in."""
    scn = copy.deepcopy(spec.base)
    for key, val in inputs.items():
        _set(scn, key.split("."), val)
    if spec.seed_key:
        _set(scn, spec.seed_key.split("."), run_seed)
    return scn


# ------------------------------------------------------------------------------ the chunks
def run_chunk(payload: dict[str, Any]) -> dict[str, Any]:
    """Worker entry point: simulate one chunk, return its columns (plain lists).

    ``payload`` holds ``base``, ``seed_key``, ``start``, ``stop``, ``seeds``, ``inputs`` (one
    dict per run), ``input_columns``, ``vary`` shapes, ``n`` and ``p``.
    """
    from .batch import error_row, metric_columns, run_batch

    # the base validated once; each run's scenario validates only the sections its keys touch
    # (Scenario.updated: the same scenario and errors as validating run_scenario's dict)
    base = _validated_base(payload["base"])
    seed_key = payload["seed_key"]
    rows: list = []
    valid, at = [], []
    for i, (s, inp) in enumerate(zip(payload["seeds"], payload["inputs"], strict=True)):
        values = dict(inp)
        if seed_key:
            values[seed_key] = s
        try:
            valid.append(base.updated(values))
        except AdaptarmError as exc:
            rows.append(error_row(exc))
            continue
        rows.append(None)
        at.append(i)
    for i, row in zip(at, run_batch(valid, parallel=False), strict=True):
        rows[i] = row
    runs = list(range(payload["start"], payload["stop"]))
    cols: dict[str, list] = {"run": runs, "seed": list(payload["seeds"])}
    for name in payload["input_columns"]:
        cols[name] = []
    names = [(key, Vary(key, "", None, tuple(shape)).columns()) for key, shape in payload["vary"]]
    for inp in payload["inputs"]:
        for key, keycols in names:
            for name, x in zip(keycols, _flat(inp[key]), strict=True):
                cols[name].append(x)
    mcols = metric_columns(payload["n"], payload["p"])
    for name in mcols:
        cols[name] = [row.get(name, math.nan) for row in rows]
    cols["controller"] = [row.get("controller", payload["law"]) for row in rows]
    cols["status"] = [row["status"] for row in rows]
    cols["engine"] = [row["engine"] for row in rows]
    return {"start": payload["start"], "stop": payload["stop"], "columns": cols}


#: per thread, the last base validated (``.last``: its JSON and the Scenario): the chunks of a
#: sweep that a worker runs share it (threads of a Dask worker each have their own)
_BASE = threading.local()


def _validated_base(base: dict[str, Any]):
    """``load_scenario(base)``, once per worker thread for the chunks of one sweep."""
    key = json.dumps(base, sort_keys=True)
    last = getattr(_BASE, "last", None)
    if last is None or last[0] != key:
        last = _BASE.last = (key, load_scenario(base))
    return last[1]


def _flat(v) -> list[float]:
    """A drawn value's elements in column order (a float, or nested lists of floats)."""
    if type(v) is float:
        return [v]
    if type(v) is list and all(type(x) is float for x in v):
        return v
    return np.asarray(v, dtype=float).reshape(-1).tolist()


def _schema(spec: SweepSpec, n: int, p: int):
    import pyarrow as pa

    from .batch import metric_columns

    fields = [pa.field("run", pa.int64()), pa.field("seed", pa.int64())]
    fields += [pa.field(c, pa.float64()) for c in spec.input_columns]
    fields += [pa.field(c, pa.float64()) for c in metric_columns(n, p)]
    fields += [pa.field(c, pa.string()) for c in ("controller", "status", "engine")]
    return pa.schema(fields)


def _chunk_rel(a: int, b: int) -> str:
    return f"{CHUNK_DIR}/runs-{a:07d}-{b:07d}.parquet"


def _windows(items: Iterable, size: int) -> Iterator[list]:
    """``items`` in lists of at most ``size``, taken lazily."""
    it = iter(items)
    while batch := list(itertools.islice(it, size)):
        yield batch


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out: Path
    runs: int
    ran: int
    reused: int
    failed: int


def _prepare_out(spec: SweepSpec, folder) -> set[tuple[int, int]]:
    """Record the spec in ``sweep.json`` and return the chunks already written (verified
    against the folder's manifest by :func:`adaptarm.io.output_folder`)."""
    if not folder.has(STATE_FILE):
        folder.write_json(
            STATE_FILE,
            {
                "fingerprint": spec.fingerprint(),
                "runs": spec.runs,
                "seed": spec.seed,
                "chunk_size": spec.chunk_size,
                "source": spec.source,
                "base": spec.base,
            },
        )
    folder.ensure_dir(CHUNK_DIR)
    return {(a, b) for a, b in spec.chunks() if folder.has(_chunk_rel(a, b))}


def run_sweep(
    spec: SweepSpec,
    out,
    *,
    backend=None,
    resume: bool = False,
    progress: bool = True,
    plots: bool = True,
    fmt: str = "png",
) -> SweepOutcome:
    """Run (or finish) a sweep into folder ``out``.

    Writes ``chunks/runs-START-STOP.parquet`` as chunks finish, then ``runs.parquet`` (all
    runs, ordered by run), ``summary.json`` and, with ``plots``, figures under ``plots/`` (in
    format ``fmt``: png, svg or pdf).
    An interruption keeps the chunks written so far; ``resume=True`` runs only missing chunks,
    and only in a folder of the same sweep (its manifest holds the spec's fingerprint). The
    folder is locked while the sweep runs: a second sweep on it is refused.
    """
    from .figure_pool import FigurePool
    from .io import output_folder

    # the figure workers start (and load Matplotlib) before the runs, forked while this process
    # has no other thread (the backend starts its workers and connections within)
    with (
        output_folder(out, "sweep", fingerprint=spec.fingerprint(), resume=resume) as folder,
        FigurePool(enabled=plots) as pool,
    ):
        outcome = _run_sweep(
            spec, folder, backend=backend, progress=progress, plots=plots, fmt=fmt, pool=pool
        )
    outcome.out = Path(out)
    return outcome


def _run_sweep(
    spec: SweepSpec,
    folder,
    *,
    backend,
    progress: bool,
    plots: bool,
    fmt: str = "png",
    pool=None,
) -> SweepOutcome:
    """The sweep itself, writing through ``folder`` (an :class:`adaptarm.io.ResumableFolder`),
    its figures drawn by ``pool`` (:func:`sweep_figures`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from .backends import LocalBackend
    from .io import write_json

    out = Path(folder.path)
    backend = backend if backend is not None else LocalBackend()
    done = _prepare_out(spec, folder)
    model = load_scenario(spec.base).model()
    n, p = model.dof, model.n_parameters
    schema = _schema(spec, n, p)
    todo = ((a, b) for a, b in spec.chunks() if (a, b) not in done)
    reused = sum(b - a for a, b in done)

    def payloads(window):
        # drawn when handed to the backend, PLAN_WINDOW chunks at a time (never all runs)
        for a, b in window:
            draws = [draw_inputs(spec, i) for i in range(a, b)]
            yield dict(
                base=spec.base,
                seed_key=spec.seed_key,
                start=a,
                stop=b,
                seeds=[d[0] for d in draws],
                inputs=[d[1] for d in draws],
                input_columns=spec.input_columns,
                vary=[(v.key, list(v.shape)) for v in spec.vary],
                n=n,
                p=p,
                law=spec.base["controller"]["law"],
            )

    bar = tqdm(
        total=spec.runs,
        initial=reused,
        unit="run",
        desc="sweep",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
        smoothing=0.05,
    )
    ran = 0
    finished: dict[tuple[int, int], Any] = {}  # the chunks of this run, as written
    try:
        with backend:
            # a lazy backend takes every chunk at once (no pause between windows)
            window_size = spec.runs if getattr(backend, "lazy", False) else PLAN_WINDOW
            for window in _windows(todo, window_size):
                for res in backend.map_unordered(run_chunk, payloads(window)):
                    table = pa.Table.from_pydict(res["columns"], schema=schema)
                    folder.write_with(
                        _chunk_rel(res["start"], res["stop"]),
                        lambda path, table=table: pq.write_table(table, path),
                    )
                    folder.keep = True  # finished chunks are kept for --resume
                    finished[res["start"], res["stop"]] = table
                    ran += res["stop"] - res["start"]
                    bar.update(res["stop"] - res["start"])
            bar.close()
            tables = []
            for a, b in spec.chunks():  # the resumed ones read back
                t = finished.pop((a, b), None)
                tables.append(
                    t if t is not None else pq.read_table(out / _chunk_rel(a, b), schema=schema)
                )
            table = pa.concat_tables(tables)
            summary = summarize(table, spec)
            with folder.staged() as stage:  # the final products, installed once all are written
                pq.write_table(table, stage / TABLE)
                write_json(stage / "summary.json", summary)
                if plots:
                    # the worst runs simulated again by the workers that ran the chunks: their
                    # compiled loop is loaded already (this process would load it first, most
                    # of a second)
                    sweep_figures(
                        table,
                        spec,
                        stage / "plots",
                        summary,
                        fmt=fmt,
                        pool=pool,
                        backend=backend if ran else None,
                    )
    finally:
        bar.close()
    return SweepOutcome(out=out, runs=spec.runs, ran=ran, reused=reused, failed=summary["failed"])


# --------------------------------------------------------------------------- summary, plots
def _final_error_norm(table) -> np.ndarray:
    cols = [c for c in table.column_names if c.startswith("final_error_")]
    F = np.column_stack([table[c].to_numpy(zero_copy_only=False) for c in cols])
    return np.sqrt((F**2).sum(axis=1))


def summarize(table, spec: SweepSpec) -> dict[str, Any]:
    """Counts, per-column statistics (mean, std, min, 5/50/95 % quantiles, max) over the
    successful runs, and the worst runs by the norm of the final error."""
    from .analysis.metrics import _clean
    from .batch import metric_columns

    status = table["status"].to_pylist()
    ok = np.array([s == "ok" for s in status])
    stats: dict[str, dict[str, Any] | None] = {}
    numeric = spec.input_columns + [
        c for c in table.column_names if c in set(metric_columns(*_dims(table)))
    ]
    for c in numeric:
        x = table[c].to_numpy(zero_copy_only=False)[ok]
        x = x[np.isfinite(x)]
        if x.size == 0:
            stats[c] = None
            continue
        q = np.quantile(x, [0.05, 0.5, 0.95])
        stats[c] = dict(
            mean=x.mean(), std=x.std(), min=x.min(), p05=q[0], p50=q[1], p95=q[2], max=x.max()
        )
    fe = _final_error_norm(table)
    good = ok & np.isfinite(fe)
    order = [i for i in np.argsort(-np.where(good, fe, 0.0), kind="stable") if good[i]]
    worst = [int(table["run"][int(i)].as_py()) for i in order[: spec.worst]]
    failures = [
        (int(r), s) for r, s in zip(table["run"].to_pylist(), status, strict=True) if s != "ok"
    ]
    return _clean(
        {
            "runs": int(table.num_rows),
            "ok": int(ok.sum()),
            "failed": int((~ok).sum()),
            "seed": spec.seed,
            "inputs": spec.input_columns,
            "statistics": stats,
            "worst_runs_by_final_error": worst,
            "first_failures": failures[:10],
        }
    )


def _dims(table) -> tuple[int, int]:
    n = sum(1 for c in table.column_names if c.startswith("final_error_"))
    p = sum(1 for c in table.column_names if c.startswith("final_parameters_"))
    return n, p


def rerun(payload: tuple[int, dict[str, Any]]) -> tuple[int, Any]:
    """Worker entry point: one run of a sweep simulated again with every signal kept,
    ``payload`` its (run, scenario dict): (run, its Result), or (run, None) where the run fails
    with an adaptarm error (a run that failed in its chunk)."""
    from .runner import simulate

    run, scn = payload
    try:
        return run, simulate(scn)
    except AdaptarmError:
        return run, None


def worst_results(spec: SweepSpec, summary: dict, backend=None) -> list[tuple[int, Any]]:
    """The worst runs of ``summary`` (``worst_runs_by_final_error``) simulated again with every
    signal kept (:func:`rerun`): their (run, Result) pairs, worst first, without those that
    fail; by ``backend`` (its ``map_unordered``) where given, otherwise here."""
    worst = summary.get("worst_runs_by_final_error") or []
    payloads = [(run, run_scenario(spec, *draw_inputs(spec, run))) for run in worst]
    done = dict(map(rerun, payloads) if backend is None else backend.map_unordered(rerun, payloads))
    return [(run, done[run]) for run in worst if done.get(run) is not None]


def sweep_figures(
    table,
    spec: SweepSpec,
    folder: Path,
    summary: dict,
    *,
    fmt: str = "png",
    pool=None,
    backend=None,
) -> list[Path]:
    """final_error_vs_inputs, distributions and worst_runs (the worst runs re-run with every
    signal kept, their events marked) in format ``fmt`` (:data:`adaptarm.style.FORMATS`), with
    the look of :mod:`adaptarm.style`, drawn by ``pool`` (a
    :class:`~adaptarm.figure_pool.FigurePool`: each figure in a worker, the worst runs
    simulated meanwhile; default one after the other, here). ``backend``: where the worst runs
    are simulated again (:func:`worst_results`; a sweep gives the one whose workers ran its
    chunks), default here."""
    from . import style as S
    from .figure_pool import FigurePool, wait_all

    S.check_format(fmt)
    folder.mkdir(parents=True, exist_ok=True)
    n, _ = _dims(table)
    ok = np.array([s == "ok" for s in table["status"].to_pylist()])
    col = lambda c: table[c].to_numpy(zero_copy_only=False)[ok]  # noqa: E731
    own = pool is None
    pool = FigurePool(enabled=False) if own else pool
    jobs = []
    try:
        inputs = spec.input_columns
        if inputs:
            log_inputs = {
                c
                for v in spec.vary
                if v.dist in ("loguniform", "scale_loguniform")
                for c in v.columns()
            }
            data = {c: col(c) for c in inputs}
            errors = [col(f"final_error_{i + 1}") for i in range(n)]
            path = folder / "final_error_vs_inputs"
            jobs.append(pool.submit(_draw_inputs, path, fmt, data, errors, log_inputs))
        names = (
            [f"rms_error_{i + 1}" for i in range(n)]
            + [f"final_error_{i + 1}" for i in range(n)]
            + [f"max_abs_torque_{i + 1}" for i in range(n)]
            + ["parameter_error_to_scaled_true"]
        )
        values = {name: col(name) for name in names}
        path = folder / "distributions"
        jobs.append(pool.submit(_draw_distributions, path, fmt, values, n, int(ok.sum())))
        worst = summary.get("worst_runs_by_final_error") or []
        if worst:
            results = worst_results(spec, summary, backend)
            jobs.append(pool.submit(_draw_worst, folder / "worst_runs", fmt, results, n))
        return wait_all(jobs)
    except BaseException:
        # every job ends before the folder is removed; the error being raised is the one to
        # report
        with contextlib.suppress(Exception):
            wait_all(jobs)
        raise
    finally:
        if own:
            pool.close()


def _draw_inputs(path: Path, fmt: str, data: dict, errors: list, log_inputs: set) -> Path:
    """final_error_vs_inputs: |e_i(T)| of each run against each varied input (``data``:
    column -> values, ``errors[i]``: |e_i(T)|)."""
    from . import style as S

    n = len(errors)
    with S.context():
        fig, axes = S.figure(
            len(data),
            n,
            width=4.2 * n + 0.4,
            row_height=2.4,
            title="final tracking error against each varied input",
            xlabels_every_row=True,
        )
        for r, (c, x) in enumerate(data.items()):
            for i in range(n):
                ax = axes[r, i]
                # one path of markers (not a scatter: 10,000 points draw at once)
                ax.plot(x, errors[i], ".", ms=2.5, alpha=0.4, color="C0", lw=0)
                S.log_axis(ax)
                if c in log_inputs:
                    S.log_axis(ax, "x")
                ax.set_xlabel(c)
                ax.set_ylabel(f"|e_{i + 1}(T)| [rad]")
        return S.save(fig, path, fmt)


def _draw_distributions(path: Path, fmt: str, values: dict, n: int, count: int) -> Path:
    """distributions: a histogram of each metric over the ``count`` runs that finished
    (``values``: metric -> values)."""
    from . import style as S

    units = {
        "rms_error": "rad",
        "final_error": "rad",
        "max_abs_torque": "N m",
        "parameter_error_to_scaled": "units of P",
    }  # (metrics.json's units)
    with S.context():
        fig, axes = S.figure(
            4,
            n,
            width=4.2 * n + 0.4,
            row_height=1.9,
            title=f"distributions over {count} runs",
            xlabels_every_row=True,
            margin={"left": 0.8},
        )
        for k, (name, x) in enumerate(values.items()):
            ax = axes.flat[k]
            x = x[np.isfinite(x)]
            if x.size and "error" in name and np.all(x > 0) and x.max() > 100 * x.min():
                # errors span decades: log-spaced bins on a log axis
                ax.hist(x, bins=np.geomspace(x.min(), x.max(), 50), histtype="stepfilled")
                S.log_axis(ax, "x")
            elif x.size:
                ax.hist(x, bins=50, histtype="stepfilled")
            ax.set_xlabel(S.label(name, units[name.rsplit("_", 1)[0]]))
            ax.set_ylabel("runs")
        for ax in list(axes.flat)[len(values) :]:
            ax.set_visible(False)
        return S.save(fig, path, fmt)


def _draw_worst(path: Path, fmt: str, results: list, n: int) -> Path:
    """worst_runs: e(t) and tau(t) of the worst runs (``results``: (run, Result) pairs), their
    events marked."""
    from . import style as S

    with S.context():
        fig, axes = S.figure(
            2,
            n,
            width=4.6 * n + 0.4,
            row_height=2.3,
            sharex=True,
            title="worst runs by final error",
        )
        first = True
        for run, res in results:
            for i in range(n):
                S.plot(axes[0, i], res.t, res.e[:, i], label=f"run {run}")
                S.plot(axes[1, i], res.t, res.tau[:, i], label=f"run {run}")
                axes[0, i].set_ylabel(f"e_{i + 1} [rad]")
                axes[1, i].set_ylabel(f"τ_{i + 1} [N m]")
                axes[1, i].set_xlabel("t [s]")
                axes[1, i].set_xlim(res.t[0], res.t[-1])
            for k, ax in enumerate(axes.flat):
                S.mark_events(ax, S.run_events(res), legend=first and k == 0)
            first = False
        axes[0, 0].legend(loc="best")
        return S.save(fig, path, fmt)


__all__ = [
    "SweepSpec",
    "load_sweep",
    "draw_inputs",
    "run_scenario",
    "run_chunk",
    "rerun",
    "worst_results",
    "run_sweep",
    "summarize",
    "SweepError",
]
