"""Run one scenario: build its objects, pick the engine, simulate, post-process.

:func:`simulate` is what ``adaptarm.simulate`` and the studies (batch, sweep, paper) call; it
sits above the scenario and analysis layers and below the studies.
"""

from __future__ import annotations

import numpy as np

from .analysis.drift import attach_drift_monitor
from .control.law import slot_module
from .control.lyapunov import lyapunov
from .jit.binding import compiled_before
from .jit.prewarm import start as start_prewarm
from .scenario import build, build_sensor, load_scenario, validate
from .simulation.compiled.engine import choose_engine
from .simulation.continuous import closed_loop_rhs, output_grid, simulate_continuous
from .simulation.result import Result, build_result
from .simulation.sampled import simulate_sampled


def simulate(scenario) -> Result:
    """Run a scenario (path, dict or :class:`~adaptarm.scenario.Scenario`) and return its
    :class:`~adaptarm.simulation.result.Result`.

    The sampled-data engine is the one ``simulation.engine`` asks for (``"auto"``: the compiled
    loop where :func:`adaptarm.jit.capability.supports` finds nothing against it).
    """
    scn = load_scenario(scenario)
    objs = build(scn)
    sim = scn["simulation"]
    plant = scn["plant"]
    engine = simulate_continuous
    if sim["mode"] == "continuous":
        _prewarm_continuous(scn, objs.controller)
        extra = {
            "method": sim["method"],
            "rtol": sim["rtol"],
            "atol": sim["atol"],
            "max_evaluations": sim["max_evaluations"],
            "max_wall_s": sim["max_wall_s"],
        }
    else:
        sensor = build_sensor(scn)
        engine = choose_engine(scn, objs, simulate_sampled, sensor)
        extra = dict(
            rate_hz=sim["rate_hz"],
            substeps=sim["substeps"],
            sensor=sensor,
            max_wall_s=sim["max_wall_s"],
        )
        if engine is not simulate_sampled:  # choose_engine has asked supports() about these
            extra["checked"] = True
    result = engine(
        objs.plant,
        objs.controller,
        objs.trajectory,
        **extra,
        duration=sim["duration"],
        output_dt=sim["output_dt"],
        initial_q=plant["initial_q"],
        initial_qd=plant["initial_qd"],
        true_model=objs.model,
        scenario=scn.frozen(),  # the Result's read-only copy, made once per scenario
    )
    # the desired motion by its specification (it was built from it): the drift monitor's
    # excitation is then cached without hashing the reference's samples
    return attach_drift_monitor(
        result, objs.model, scn["drift_monitor"], motion_key=scn.motion_key()
    )


#: the function of a law's slot module that a continuous run calls first (at each evaluation of
#: the right-hand side): a cache of it says the law's Python-engine functions compiled before
_FIRST_SLOT_FUNCTION = "law_signals_py"


def _prewarm_continuous(scn, controller) -> None:
    """Where the law's compiled functions have no cache yet (the first continuous run of its
    law on this machine), start :func:`warm_continuous_run` in a second process
    (:mod:`adaptarm.jit.prewarm`, where a core is free). Only for the built-in laws: the second
    process runs no code of the user's own (a law file's class, which may have effects of its
    own, runs once, in the run)."""
    law_set = getattr(type(controller), "law_set", None)
    if law_set is None or not all(getattr(c, "builtin", False) for c in law_set()):
        return
    slot = slot_module(law_set())
    if slot.__name__ in _SLOTS_SEEN:  # (asked once per process: the disk is not read per run)
        return
    _SLOTS_SEEN.add(slot.__name__)
    if not compiled_before(slot, _FIRST_SLOT_FUNCTION):
        start_prewarm("adaptarm.runner:warm_continuous_run", scn.frozen(), scn.source)


#: the law-slot modules :func:`_prewarm_continuous` has asked about in this process
_SLOTS_SEEN: set[str] = set()


def warm_continuous_run(scenario, source: str | None = None) -> None:
    """Compile what a first continuous run of ``scenario`` compiles (some ten functions of a few
    tenths of a second each), in a second process while the run integrates,
    with the argument types the run gives each and in the reverse order: what the run reaches
    last first, so that the two processes meet in the middle and each function is compiled
    once. The run's last steps are the Result's metric row, the drift monitor's regressor over
    the run, V of Eq. (A1) along it and the reference on the output grid (on arrays of the
    run's types, their values not the run's), then the closed loop's right-hand side, which
    the run evaluates first: the plant's q'', the law, the reference. Nothing is written but
    Numba's disk cache.
    """
    scn = validate(scenario, source)
    objs = build(scn)
    plant, controller, trajectory, model = objs.plant, objs.controller, objs.trajectory, objs.model
    sim, n = scn["simulation"], plant.dof
    t = output_grid(sim["duration"], sim["output_dt"])
    start = trajectory(0.0).q_d.copy()
    y0 = np.concatenate((start, np.zeros(n), controller.initial_state()))
    Y = np.tile(y0, (t.size, 1))  # (the integrator's states on the output grid)
    q, qd, X = Y[:, :n], Y[:, n : 2 * n], Y[:, 2 * n :]
    e = np.zeros((t.size, n))
    result = build_result(
        t=t,
        q=q,
        qd=qd,
        X=X,
        ref=(q, qd, qd),
        e=e,
        r=e,
        tau=e,
        V=np.zeros(t.size),
        plant=plant,
        controller=controller,
        true_model=model,
    )
    result.metrics()
    attach_drift_monitor(result, model, scn["drift_monitor"], motion_key=scn.motion_key())
    z, P_hat = X[:, controller.slice_z], X[:, controller.slice_P_hat]
    lyapunov(model, controller, plant.input_scaling, q, e, z, P_hat)
    trajectory.sample(t)
    # the right-hand side's parts in the reverse order too: the plant's q'', the law, then the
    # right-hand side as the integrator calls it (its reference first)
    piece = plant.piece(0.0, sim["duration"])
    piece.acceleration(0.0, y0[:n], y0[n : 2 * n], np.zeros(n))
    controller.evaluate(0.0, y0[:n], y0[n : 2 * n], trajectory(0.0), y0[2 * n :])
    closed_loop_rhs(piece, controller, trajectory)(0.0, y0)


__all__ = ["simulate", "warm_continuous_run"]
