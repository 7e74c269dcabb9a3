"""Run one scenario: build its objects, pick the engine, simulate, post-process.

:func:`simulate` is what ``adaptarm.simulate`` and the studies (batch, sweep, paper) call; it
sits above the scenario and analysis layers and below the studies.
"""

from __future__ import annotations

from .analysis.drift import attach_drift_monitor
from .scenario import build, build_sensor, load_scenario
from .simulation.compiled.engine import choose_engine
from .simulation.continuous import simulate_continuous
from .simulation.result import Result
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


__all__ = ["simulate"]
