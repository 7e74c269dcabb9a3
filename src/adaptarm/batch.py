"""Batches of closed-loop runs that differ only in numbers, as one compiled call.

:func:`run_batch` takes many scenarios (true A, P_hat(0), gains, filters, trajectories, ...),
groups the ones the compiled loop supports by their array shapes and sample plan, and runs each
group with calls of :func:`adaptarm.simulation.compiled._loop.simulate_batch` (parts of the group
over threads, no Python-level loop per control step). The per-run metrics are those of
:func:`adaptarm.analysis.metrics.compute_metrics` (``metrics.json``), computed inside the kernel
on the same output grid, flattened by :func:`flatten_metrics`. Runs the compiled loop does not
support are simulated one by one through :func:`adaptarm.runner.simulate`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .analysis.drift import DEFAULTS, input_scaling_estimate, monitor_applies, ratio_estimate
from .control.kernels import stack_laws
from .errors import AdaptarmError
from .jit.binding import first_call
from .jit.capability import supports
from .simulation.compiled.engine import SAMPLED_TRAJECTORY, STATUS, kernels_for, pack_run
from .simulation.sampled import sample_plan, sample_times
from .simulation.summary import ROW_FIELDS, drift_summary, metrics_dict, row_size


def flatten_metrics(metrics: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """metrics.json as one flat row: nested keys joined by ``_``, list entries numbered from 1.

    ``{"rms_error": [a, b], "lyapunov": {"V0": v}}`` gives ``rms_error_1, rms_error_2,
    lyapunov_V0``; None (a NaN in metrics.json) and a string entry of a list (the drift
    monitor's ``"not excited"``) become NaN.
    """
    out: dict[str, Any] = {}
    _flatten_into(out, metrics, prefix)
    return out


#: (name, length) -> the column names of a list entry (the same few for every run)
_LIST_NAMES: dict[tuple[str, int], tuple[str, ...]] = {}


def _flatten_into(out: dict[str, Any], metrics: dict[str, Any], prefix: str) -> None:
    for key, val in metrics.items():
        name = f"{prefix}{key}"
        if type(val) is float:
            out[name] = val
        elif isinstance(val, dict):
            _flatten_into(out, val, f"{name}_")
        elif isinstance(val, (list, tuple)):
            names = _LIST_NAMES.get((name, len(val)))
            if names is None:
                if len(_LIST_NAMES) > 4096:
                    _LIST_NAMES.clear()
                names = _LIST_NAMES[name, len(val)] = tuple(
                    f"{name}_{i + 1}" for i in range(len(val))
                )
            for col, v in zip(names, val, strict=True):
                out[col] = (
                    v
                    if type(v) is float
                    else math.nan
                    if v is None or isinstance(v, str)
                    else float(v)
                )
        elif val is None:
            out[name] = math.nan
        elif isinstance(val, str):
            out[name] = val
        else:
            out[name] = float(val)


def metric_columns(n: int, p: int) -> list[str]:
    """Names of the numeric columns of :func:`flatten_metrics` for n joints, p parameters."""
    cols = []
    for key in ROW_FIELDS:
        cols += [f"{key}_{i + 1}" for i in range(n)]
    cols += [f"final_parameters_{j + 1}" for j in range(p)]
    cols += [
        "parameter_error_to_true",
        "parameter_error_to_scaled_true",
        "lyapunov_V0",
        "lyapunov_V_final",
        "lyapunov_max_increase",
        "duration",
    ]
    for key in DRIFT_VECTORS:
        cols += [f"drift_monitor_{key}_{i + 1}" for i in range(n)]
    cols.append("drift_monitor_tolerance")
    return cols


#: per-joint entries of metrics.json's ``drift_monitor`` (NaN where the monitor is off)
DRIFT_VECTORS = (
    "ratio_estimate",
    "expected_ratio",
    "true_ratio",
    "flagged",
    "flagged_since",
    "input_scaling_estimate",
    "excited",
)


def _json_key(obj, memo: dict) -> str:
    """``json.dumps(obj, sort_keys=True)``, once per object (scenarios made by
    :meth:`adaptarm.scenario.Scenario.updated` share their untouched sections); ``memo``
    holds the object, so its id stays its own while the memo lives."""
    hit = memo.get(id(obj))
    if hit is None:
        hit = memo[id(obj)] = (obj, json.dumps(obj, sort_keys=True))
    return hit[1]


def _reference_excited(ra, model, cache: dict, key, drift_monitor=None) -> np.ndarray:
    """Rows excited by the end along the desired motion on the output grid (as
    :func:`adaptarm.analysis.excitation.excitation` finds on the run's Result), cached per
    reference and robot."""
    if key not in cache:
        from .analysis.drift import excitation_settings
        from .analysis.excitation import reference_excitation

        idx = np.arange(ra.n_out) * ra.every
        window, threshold = excitation_settings(drift_monitor)
        exc = reference_excitation(
            idx * ra.h,
            model,
            ra.ref[0][idx],
            ra.ref[1][idx],
            ra.ref[2][idx],
            window=window,
            threshold=threshold,
        )
        cache[key] = exc.excited_so_far[-1]
    return cache[key]


def _kernel_metrics(
    row, x_final, controller, model, A, n_out, last_t, drift=None
) -> dict[str, Any]:
    """The metrics.json dict of one run from the kernel's metric row and final state (the
    same :func:`adaptarm.simulation.summary.metrics_dict` as for a Result)."""
    P = np.asarray(model.parameters, float)
    return metrics_dict(
        row,
        n_out,
        P_final=x_final[controller.slice_P_hat],
        true_parameters=P,
        target_parameters=P * model.block_scaling(controller.A_hat / np.asarray(A, float)),
        law=controller.law,
        duration=last_t,
        drift=drift,
    )


def _sim_kwargs(scn) -> dict[str, Any]:
    sim, plant = scn["simulation"], scn["plant"]
    return dict(
        duration=sim["duration"],
        rate_hz=sim["rate_hz"],
        output_dt=sim["output_dt"],
        substeps=sim["substeps"],
        initial_q=plant["initial_q"],
        initial_qd=plant["initial_qd"],
    )


def run_batch(scenarios: Iterable, *, parallel: bool = True) -> list[dict[str, Any]]:
    """Simulate many scenarios; one flat row per scenario, in order.

    Parameters
    ----------
    scenarios : iterable of Scenario, dict or path
        Sampled-mode scenarios (``simulation.mode = "sampled"``) that the compiled loop supports
        run as compiled batches; any other scenario runs through :func:`adaptarm.runner.simulate`.
    parallel : bool
        Spread each compiled batch over threads, one per core (``NUMBA_NUM_THREADS``, the
        core count by default; the compiled batch releases the GIL). Workers that are
        themselves threads (Dask) or processes pass False.

    Returns
    -------
    list of dict
        :func:`flatten_metrics` of each run's metrics.json, plus ``status`` (``"ok"`` or the
        one-line error) and ``engine`` (``"compiled"`` or ``"python"``). A failed run has NaN
        metrics.
    """
    from .scenario import build, load_scenario

    rows: list[dict[str, Any] | None] = []
    groups: dict[tuple, list] = {}
    refs: dict[tuple[str, Any, Any], int] = {}
    ref_arrays: list = []
    memo: dict = {}
    for idx, spec in enumerate(scenarios):
        rows.append(None)
        try:
            scn = load_scenario(spec)
            objs = build(scn)
        except AdaptarmError as exc:
            rows[idx] = error_row(exc)
            continue
        sim = scn["simulation"]
        from .scenario import build_sensor  # noqa: I001

        sensor = build_sensor(scn)
        reason = supports(
            objs.plant,
            objs.controller,
            sensor,
            mode=sim["mode"],
            metrics_only=True,
            drift_monitor=scn.data.get("drift_monitor"),
        )
        if sim.get("engine") == "python" or reason is not None:
            rows[idx] = _simulate_row(scn)
            continue
        kw = _sim_kwargs(scn)
        ref_key = (_json_key(scn["trajectory"], memo), sim["duration"], sim["rate_hz"])
        try:
            if ref_key not in refs:
                n_samples, _, h = sample_plan(sim["duration"], sim["rate_hz"], sim["output_dt"])
                ref = objs.trajectory.sample(sample_times(n_samples, h))
                refs[ref_key] = len(ref_arrays)
                ref_arrays.append(tuple(np.ascontiguousarray(a, float) for a in ref))
            ra = pack_run(
                objs.plant,
                objs.controller,
                objs.trajectory,
                true_model=objs.model,
                ref=ref_arrays[refs[ref_key]],
                checked=True,
                **kw,
            )
        except AdaptarmError as exc:
            rows[idx] = {"status": f"error: {exc}", "engine": "compiled"}
            continue
        if not ra.plain:  # faults, friction or a sensor: one (compiled) run at a time
            rows[idx] = _simulate_row(scn)
            continue
        ks = kernels_for(objs.model)
        assert ks is not None  # pack_run packed it: the model has kernels
        key = (
            ra.loop.__name__,
            ks.geometry_key(ra.geom),
            objs.controller.dof,
            objs.controller.n_parameters,
            objs.controller.n_states,
            ra.n_samples,
            ra.every,
            ra.h,
            ra.substeps,
            ra.plant_bps.tobytes(),
        )
        groups.setdefault(key, []).append((idx, ra, refs[ref_key], objs, scn))

    for members in groups.values():
        _run_group(members, ref_arrays, rows, parallel=parallel)
    return rows  # type: ignore[return-value]


def error_row(exc: Exception, engine: str = "") -> dict[str, Any]:
    """The row of a run that failed with ``exc`` (its one-line message; NaN metrics)."""
    return {"status": f"error: {exc}", "engine": engine}


def _simulate_row(scn) -> dict[str, Any]:
    """The metric row of one run by :func:`adaptarm.runner.simulate` (its own engine choice)."""
    from .runner import simulate

    try:
        res = simulate(scn)
        row = flatten_metrics(res.metrics())
        row.update(status="ok", engine=res.solver.get("engine", "python"))
    except AdaptarmError as exc:
        row = {"status": f"error: {exc}", "engine": "python"}
    return row


def _run_group(members: Sequence, ref_arrays, rows, *, parallel: bool) -> None:
    ra0 = members[0][1]
    loop = ra0.loop
    R = len(members)
    used = sorted({m[2] for m in members})
    local = {u: i for i, u in enumerate(used)}
    Qd, QDd, QDDd = (np.stack([ref_arrays[u][k] for u in used]) for k in range(3))
    stack = lambda get: np.ascontiguousarray(np.stack([get(m[1]) for m in members]))  # noqa: E731
    S = stack_laws([m[1].law for m in members])
    lyap = {k: stack(lambda ra, k=k: np.asarray(ra.lyap[k], float)) for k in ("LKi", "ML", "Q_inv")}
    lyap["want_V"] = np.array([m[1].lyap["want_V"] for m in members], dtype=np.bool_)
    X0 = stack(lambda ra: ra.x0)
    metrics = np.empty((R, row_size(ra0.q0.size)))
    X_final = np.empty_like(X0)
    status = np.zeros(R, dtype=np.int64)
    k_done = np.zeros(R, dtype=np.int64)
    ctl = np.zeros(3)  # ctl[0] = 1 stops the running parts (simulate_batch)
    P = stack(lambda ra: ra.P)
    P.setflags(write=False)  # as a single run's P: the batch shares that run's compiled loop
    args = (
        SAMPLED_TRAJECTORY,
        stack(lambda ra: ra.q0),
        stack(lambda ra: ra.qd0),
        X0,
        np.array([local[m[2]] for m in members], dtype=np.int64),
        Qd,
        QDd,
        QDDd,
        ra0.h,
        ra0.n_samples,
        ra0.every,
        ra0.substeps,
        ra0.plant_bps,
        P,
        ra0.geom,
        stack(lambda ra: ra.A),
        S,
        lyap["want_V"],
        lyap["LKi"],
        lyap["ML"],
        lyap["Q_inv"],
        metrics,
        X_final,
        status,
        k_done,
        ctl,
    )
    fn = loop.simulate_batch
    from numba import config

    threads = min(R, config.NUMBA_NUM_THREADS) if parallel else 1
    with first_call(loop, fn):  # a cold cache: one process compiles, the others load it
        # the batch in parts over a pool of threads (the kernel releases the GIL, and a run's
        # numbers do not depend on the part it is in); in a process that has not called the
        # function yet, the first part runs alone first (it compiles or loads the function)
        cuts = np.linspace(0, R, 4 * threads + 1 if threads > 1 else 2).astype(int)
        parts = list(zip(cuts[:-1], cuts[1:], strict=True))
        if len(parts) == 1 or not fn.overloads:
            fn(*parts.pop(0), *args)
        if parts:
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(threads)
            try:
                for f in [pool.submit(fn, lo, hi, *args) for lo, hi in parts]:
                    f.result()
            except BaseException:  # Ctrl-C: the running parts stop at their next look at ctl
                ctl[0] = 1
                raise
            finally:  # the parts not started are dropped
                pool.shutdown(wait=True, cancel_futures=True)
    n_out = ra0.n_out
    last_t = ((n_out - 1) * ra0.every) * ra0.h
    gates: dict = {}
    memo: dict = {}
    for r, (idx, ra, _, objs, scn) in enumerate(members):
        if status[r]:
            rows[idx] = {
                "status": f"error: {STATUS[int(status[r])]} at t = {k_done[r] * ra.h:g} s",
                "engine": "compiled",
            }
            continue
        dm = scn["drift_monitor"]
        ctrl = objs.controller
        gate_key = (
            members[r][2],
            ra.every,
            _json_key(scn["robot"], memo),
            dm.get("excitation_window"),
            dm.get("excitation_threshold"),
        )
        drift = final_drift_summary(
            X_final[r][ctrl.slice_P_hat],
            objs.model,
            dm,
            law=ctrl.law,
            A_hat=ctrl.A_hat,
            input_scaling=objs.plant.input_scaling,
            excited=lambda ra=ra, objs=objs, k=gate_key, dm=dm: _reference_excited(
                ra, objs.model, gates, k, dm
            ),
        )
        row = flatten_metrics(
            _kernel_metrics(
                metrics[r],
                X_final[r],
                objs.controller,
                objs.model,
                objs.plant.input_scaling,
                n_out,
                last_t,
                drift,
            )
        )
        row.update(status="ok", engine="compiled")
        rows[idx] = row


def final_drift_summary(
    P_final, model, config: dict | None, *, law: str | None, A_hat, input_scaling, excited
) -> dict[str, Any] | None:
    """metrics.json's ``drift_monitor`` entry of a run from its final estimate alone: what
    :func:`adaptarm.simulation.summary.drift_summary` gives for the Result that
    :func:`adaptarm.analysis.drift.attach_drift_monitor` returns,
    for a monitor without ``tolerance`` (the one reading only the last sample; flags need
    every sample). Used by the batch runner, which keeps no time series.

    Parameters
    ----------
    P_final : array_like, shape (p,)
        P_hat(T).
    model : RobotModel
        The controller's model.
    config : dict or None
        The scenario's ``[drift_monitor]`` section.
    law : str
        The controller's law (``describe()["law"]``).
    A_hat, input_scaling : array_like, shape (n,)
        The controller's A_hat and the plant's A (at the end).
    excited : callable
        Called (only when the monitor runs) for the rows excited by the end, shape (n,) bool.

    Returns
    -------
    dict or None
        None where the monitor does not run
        (:func:`adaptarm.analysis.drift.monitor_applies`).
    """
    cfg = dict(DEFAULTS)
    cfg.update(config or {})
    if not monitor_applies(cfg, law, model):
        return None
    if cfg.get("tolerance") is not None:
        raise ValueError("the drift monitor's flags (a tolerance) need every sample")
    P_hat = np.asarray(P_final, float)[None, :]
    A_hat = np.asarray(A_hat, float)
    G = np.asarray(excited(), bool)[None, :]
    extra = {
        "drift_excited": G.astype(float),
        "drift_ratio": ratio_estimate(P_hat, model, A_hat, G),
    }
    if cfg.get("nominal_parameters") is not None:
        extra["drift_input_scaling"] = input_scaling_estimate(
            P_hat, model, A_hat, cfg["nominal_parameters"], G
        )
    from types import SimpleNamespace

    # the fields of a one-sample Result that drift_summary reads
    last = SimpleNamespace(
        extra=extra,
        scenario={"drift_monitor": config},
        input_scaling_estimate=A_hat,
        input_scaling=np.asarray(input_scaling, float),
    )
    return drift_summary(last)
