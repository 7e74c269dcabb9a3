"""Guards against runs that cannot mean anything: divergence, runaway solvers, numbers beyond
float range, gains outside Theorem 3.1, impossible URDF inertias. Each is a one-line error."""

import copy
import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import adaptarm
from adaptarm.cli import main
from adaptarm.control.filters import ErrorFilter
from adaptarm.errors import ModelError, ScenarioError, SimulationError
from adaptarm.paper import paper_scenarios

BASE = paper_scenarios()["adaptive"].to_dict()


def _scn(**sections):
    d = copy.deepcopy(BASE)
    for sec, vals in sections.items():
        d[sec].update(vals)
    if d["simulation"].get("mode") == "sampled":  # the continuous solver's keys do not apply
        for key in ("method", "rtol", "atol", "max_evaluations"):
            if key not in sections.get("simulation", {}):
                d["simulation"].pop(key)
    return d


def test_diverging_sampled_loop_is_a_simulation_error():
    d = _scn(simulation={"duration": 2.0, "output_dt": 0.1, "mode": "sampled", "rate_hz": 10.0})
    with pytest.raises(SimulationError, match="diverged"):
        adaptarm.simulate(d)


def test_runaway_continuous_solver_stops_at_its_budget():
    d = _scn(controller={"gamma": 1e12}, simulation={"duration": 0.05, "max_evaluations": 20000})
    with pytest.raises(SimulationError, match="right-hand-side evaluations"):
        adaptarm.simulate(d)


def test_diverging_run_from_the_command_line_is_one_line(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(
        adaptarm.paper.paper_scenario_path()
        .read_text()
        .replace("duration = 5.0", 'duration = 2.0\nmode = "sampled"\nrate_hz = 10.0')
        .replace("output_dt = 0.001", "output_dt = 0.1")
        .replace("rtol = 1e-8", "")
    )
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "diverged" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "sections, message",
    [
        ({"simulation": {"duration": 10**400}}, "simulation.duration: must be finite"),
        ({"controller": {"K": [10**400, 1.0]}}, "controller.K[0]: must be finite"),
        (
            {"simulation": {"mode": "sampled", "substeps": 10**6}},
            "simulation.substeps: must be at most",
        ),
        (
            {"simulation": {"mode": "sampled", "rate_hz": 1e12, "duration": 1.0}},
            "samples is over the limit",
        ),
        (
            {
                "simulation": {
                    "mode": "sampled",
                    "duration": 1e5,
                    "output_dt": 10.0,
                    "substeps": 1000,
                }
            },
            "1e+08 samples (duration x rate_hz) x 1000 substeps is 1e+11 plant steps, "
            "over the limit",
        ),
        (
            {"simulation": {"mode": "sampled", "output_dt": 0.0025}},
            "whole number of sample periods",
        ),
        (
            {"simulation": {"mode": "sampled", "duration": 0.05, "output_dt": 0.003}},
            "whole number of output",
        ),
        ({"simulation": {"rtol": 10.0}}, "simulation.rtol: must be below 1"),
    ],
)
def test_out_of_range_numbers_are_scenario_errors(sections, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        adaptarm.load_scenario(_scn(**sections))


def test_gamma_coupling_rows_is_rejected():
    G = 0.5 * np.eye(8)
    G[0, 5] = G[5, 0] = 0.1  # P1 (row 1) with P6 (row 2)
    with pytest.raises(
        ScenarioError, match="controller.gamma: couples the parameter blocks of rows 1 and 2"
    ):
        adaptarm.load_scenario(_scn(controller={"gamma": G.tolist()}))
    G = 0.5 * np.eye(8)
    G[0, 1] = G[1, 0] = 0.1  # within row 1: allowed
    adaptarm.load_scenario(_scn(controller={"gamma": G.tolist()}))


def test_lyapunov_undefined_for_full_Ki_with_unequal_scaling():
    d = _scn(
        plant={"input_scaling": [0.4, 1.6]},
        controller={"Ki": [[40.0, 30.0], [30.0, 40.0]]},
        simulation={"duration": 0.2},
    )
    res = adaptarm.simulate(d)
    assert np.all(np.isnan(res.V))
    d["plant"]["input_scaling"] = [0.6, 0.6]  # A A_hat^-1 = 0.6 I: symmetric again
    assert np.all(np.isfinite(adaptarm.simulate(d).V))


def test_filter_high_frequency_gain_checked_relatively():
    with pytest.raises(ModelError, match="high-frequency gain"):
        ErrorFilter.transfer_functions([[1e-9]], [[2e-9, 1e-8]])
    f = ErrorFilter.transfer_functions([[1e-9]], [[1e-9, 5e-9]])  # = 1/(s + 5)
    np.testing.assert_allclose(f.c, [5.0])


TWO_LINK_URDF = """<robot name="r">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.0"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="{m2}"/><origin xyz="0.5 0 0"/>
    <inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
</robot>
"""


@pytest.mark.parametrize(
    "m2, i, message", [(-1.0, 0.1, "mass -1"), (1.0, -0.5, "impossible inertia")]
)
def test_impossible_urdf_inertias_are_rejected(tmp_path, m2, i, message):
    from adaptarm.models import from_urdf

    p = tmp_path / "r.urdf"
    p.write_text(TWO_LINK_URDF.format(m2=m2, i=i))
    with pytest.raises(ModelError, match=message):
        from_urdf(str(p))
    p.write_text(TWO_LINK_URDF.format(m2=1.0, i=0.1))
    assert from_urdf(str(p)).dof == 2


def test_duplicate_locked_joint_is_rejected():
    from adaptarm.models import from_urdf
    from adaptarm.models.robots import urdf_path

    with pytest.raises(ModelError, match="listed twice"):
        from_urdf(urdf_path("panda"), locked_joints=["panda_finger_joint1", "panda_finger_joint1"])


# ------------------------------------------------------------------- keys mean what they say
def _raw(**sections):
    """The paper's scenario as written (not normalised), with sections updated."""
    d = copy.deepcopy(BASE)
    for sec in ("simulation",):
        d[sec] = {"duration": 0.2, "output_dt": 0.01}
    for sec, vals in sections.items():
        d[sec].update(vals)
    return d


def _one_line_error(exc_type, fn, *args):
    with pytest.raises(exc_type) as info:
        fn(*args)
    text = str(info.value)
    assert "\n" not in text, text
    return text


@pytest.mark.parametrize(
    "key, value", [("method", "RK45"), ("rtol", 1e-6), ("atol", 1e-9), ("max_evaluations", 1000)]
)
def test_continuous_solver_keys_are_refused_in_sampled_mode(key, value):
    d = _raw(simulation={"mode": "sampled", key: value})
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, d)
    assert text == f"simulation.{key}: only with mode = 'continuous'"
    # a sampled scenario, normalised, holds none of them and validates again unchanged
    del d["simulation"][key]
    scn = adaptarm.load_scenario(d)
    assert key not in scn["simulation"]
    assert adaptarm.load_scenario(scn.to_dict()).to_dict() == scn.to_dict()


@pytest.mark.parametrize(
    "key, value", [("engine", "compiled"), ("rate_hz", 500.0), ("substeps", 2)]
)
def test_sampled_keys_are_refused_in_continuous_mode_saying_where_they_apply(key, value):
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, _raw(simulation={key: value}))
    assert text == f"simulation.{key}: only with mode = 'sampled'"


@pytest.mark.parametrize(
    "section, change, message",
    [
        (
            "controller",
            {"law": "computed-torque", "Kp": 100.0, "Kv": 20.0},
            "controller.K: only with law = 'adaptive' or 'non-adaptive' or 'slotine-li' or "
            "'composite' or 'concurrent-learning'",
        ),
        (
            "controller",
            {"Kp": 100.0},
            "controller.Kp: only with law = 'computed-torque' or 'pd-gravity'",
        ),
        (
            "controller",
            {"law": "non-adaptive"},
            "controller.gamma: only with law = 'adaptive' or 'slotine-li' or 'composite' or "
            "'concurrent-learning'",
        ),
        (
            "trajectory",
            {"amplitude": [[0.1], [0.1]]},
            "trajectory.amplitude: only with kind = 'sines'",
        ),
        (
            "controller",
            {"robust": {"kind": "sigma", "sigma": 0.1, "width": 0.01}},
            "controller.robust.width: only with kind = 'deadzone'",
        ),
        (
            "plant",
            {"disturbance": {"kind": "constant", "amplitude": [0.1, 0.1], "frequency": 2.0}},
            "plant.disturbance.frequency: only with kind = 'sine'",
        ),
    ],
)
def test_keys_of_another_choice_are_refused_saying_where_they_apply(section, change, message):
    d = _raw(**{section: change})
    if change.get("law") == "computed-torque":
        for k in ("Ki", "gamma", "initial_parameters"):
            d["controller"].pop(k)
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, d)
    assert text.startswith(message), text


def test_tolerance_below_what_the_solver_uses_is_refused():
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, _raw(simulation={"rtol": 1e-300}))
    assert text.startswith("simulation.rtol: must be at least 2.22e-14")
    assert adaptarm.load_scenario(_raw(simulation={"rtol": 1e-13}))["simulation"]["rtol"] == 1e-13


# ----------------------------------------------------------------- the Python API takes NumPy
def test_numpy_scalars_and_arrays_are_taken_as_numbers_and_lists():
    plain = _raw(drift_monitor={"enabled": True})
    d = copy.deepcopy(plain)
    d["controller"].update(
        K=np.array([20.0, 20.0]),
        Ki=np.int64(40),
        gamma=np.float32(0.5) * np.eye(8),
        initial_parameters=np.asarray(plain["controller"]["initial_parameters"]),
    )
    d["plant"]["input_scaling"] = [np.float64(0.6), np.float16(0.6)]
    d["simulation"]["duration"] = np.int32(2)
    d["drift_monitor"]["enabled"] = np.bool_(True)
    scn = adaptarm.load_scenario(d)
    plain["controller"].update(K=[20.0, 20.0], Ki=40.0, gamma=(0.5 * np.eye(8)).tolist())
    plain["plant"]["input_scaling"] = [0.6, float(np.float16(0.6))]
    plain["simulation"]["duration"] = 2.0
    assert scn.to_dict() == adaptarm.load_scenario(plain).to_dict()
    import json

    json.dumps(scn.to_dict())  # plain Python types only


@pytest.mark.parametrize(
    "change, message",
    [
        ({"K": [np.bool_(True), 20.0]}, "controller.K[0]: must be a number, got True"),
        ({"K": [True, 20.0]}, "controller.K[0]: must be a number, got True"),
        ({"gamma": np.complex128(0.5)}, "controller.gamma: must be a number"),
        ({"K": np.array([20.0, 20.0 + 1j])}, "controller.K[0]: must be a number, got (20+0j)"),
        ({"gamma": np.float64("nan")}, "controller.gamma: must be finite"),
    ],
)
def test_numpy_values_that_are_not_real_numbers_are_refused(change, message):
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, _raw(controller=change))
    assert text.startswith(message), text


@pytest.mark.parametrize("where", ["top", "section", "nested"])
def test_a_non_string_key_is_a_one_line_scenario_error(where):
    d = _raw()
    if where == "top":
        d[1] = {}
    elif where == "section":
        d["controller"][("K",)] = 1.0
    else:
        d["controller"]["filter"] = {5.0: 1.0}
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, d)
    assert "keys must be strings" in text


def test_urdf_nan_mass_is_reported_as_nan(tmp_path):
    from adaptarm.models import from_urdf

    p = tmp_path / "r.urdf"
    p.write_text(TWO_LINK_URDF.format(m2="nan", i=0.1))
    with pytest.raises(ModelError, match=r"link 'l2' has mass 'nan'"):
        from_urdf(str(p))
    p.write_text(TWO_LINK_URDF.format(m2=1.0, i="inf"))
    with pytest.raises(ModelError, match=r"link 'l2' has inertia ixx 'inf'"):
        from_urdf(str(p))


# ---------------------------------------------------------------------------- runaway inputs
def test_output_samples_beyond_the_available_memory_are_refused(monkeypatch):
    from adaptarm import scenario

    monkeypatch.setattr(scenario, "available_memory", lambda: 2**30)  # 1 GiB free
    # 2e6 samples x (17 n + 3 p + 2) x 8 bytes = 0.96 GB, over half of 1 GiB
    d = _raw(simulation={"duration": 2000.0, "output_dt": 1e-3})
    text = _one_line_error(ScenarioError, adaptarm.load_scenario, d)
    assert text.startswith("simulation.output_dt: 2e+06 output samples need about 0.894 GiB")
    assert "shorten simulation.duration" in text
    d["simulation"]["output_dt"] = 1e-2  # 2e5 samples: 96 MB
    adaptarm.load_scenario(d)
    assert scenario.output_bytes(2_000_000, 2, 8) == 2_000_000 * 60 * 8
    # an output under SMALL_OUTPUT_BYTES (5 s at 1 ms: 2.4 MB) is not weighed at all
    monkeypatch.setattr(scenario, "available_memory", lambda: 0)
    d["simulation"].update(duration=5.0, output_dt=1e-3)
    adaptarm.load_scenario(d)
    d["simulation"]["duration"] = 200.0  # 96 MB: weighed, and refused with nothing free
    assert "need about" in _one_line_error(ScenarioError, adaptarm.load_scenario, d)


def test_duration_is_bounded():
    text = _one_line_error(
        ScenarioError,
        adaptarm.load_scenario,
        _raw(simulation={"duration": 1e308, "output_dt": 1e306}),
    )
    assert text.startswith("simulation.duration: must be at most 1e+06 s")


@pytest.mark.parametrize(
    "change", [{"K": [1e308, 1e308]}, {"gamma": 1e308}, {"filter": {"lambda": 1e308}}]
)
def test_a_stalled_solver_stops_in_one_line_naming_the_cause(change):
    # the budget would stop these only after 2e5 evaluations (about 10 s); the stall check
    # sees after 1e4 that time no longer advances (it crept at t = 1e-305 s)
    d = _raw(controller=change, simulation={"duration": 5.0, "max_evaluations": 200_000})
    text = _one_line_error(SimulationError, adaptarm.simulate, d)
    assert text.startswith("the solver stalled at t = ")
    assert "gains (controller.K, Ki, gamma), the filter (lambda)" in text


def test_a_slowly_stepping_but_advancing_solver_is_not_a_stall():
    from adaptarm.simulation.continuous import STALL_WINDOW, _Budget

    b = _Budget(1e9)
    for k in range(3 * STALL_WINDOW):  # 1e-9 s a step: slow, but not stalled
        b.spend(k * 1e-9)
    with pytest.raises(SimulationError, match="stalled at t = 1e-05 s"):
        for k in range(3 * STALL_WINDOW):
            b.spend(1e-5 + 1e-300 * k)


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_the_wall_time_budget_stops_a_run(mode):
    sim = {"duration": 5.0, "output_dt": 0.01, "max_wall_s": 1e-3}
    if mode == "sampled":
        sim.update(mode="sampled", engine="python")  # the Python loop checks it
    text = _one_line_error(SimulationError, adaptarm.simulate, _raw(simulation=sim))
    assert text.startswith("over simulation.max_wall_s = 0.001 s of wall time at t = ")


def _long_compiled(**sim):
    """The paper's arm in the compiled sampled loop: 100 s at 1000 RK4 substeps a sample (some
    20 s or more), after a short run of the same scenario (compiles or loads the loop)."""
    d = _raw(
        simulation={
            "mode": "sampled",
            "engine": "compiled",
            "substeps": 1000,
            "duration": 0.01,
            "output_dt": 0.01,
        }
    )
    assert adaptarm.simulate(d).solver["engine"] == "compiled"
    d["simulation"].update({"duration": 100.0, **sim})
    return d


def test_the_wall_time_budget_stops_the_compiled_loop():
    d = _long_compiled(max_wall_s=1.0)
    text = _one_line_error(SimulationError, adaptarm.simulate, d)
    assert text.startswith("over simulation.max_wall_s = 1 s of wall time at t = ")
    t = float(text.split("at t = ")[1].split(" s")[0])
    assert 0.0 < t < 100.0  # stopped inside the run, not at its end


def test_ctrl_c_stops_the_compiled_loop():
    import os
    import signal
    import subprocess
    import time

    d = _long_compiled(duration=400.0)  # a minute or more to its end
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT is not Python's KeyboardInterrupt in this process")
    # Ctrl-C from outside, 1 s into the run (an outside process: this one is busy)
    killer = subprocess.Popen(["sh", "-c", f"sleep 1; kill -INT {os.getpid()}"])
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            adaptarm.simulate(d)
            time.sleep(5)  # (a signal handled only after the run would land here)
    finally:
        killer.wait()
    # the loop stopped within a block of samples (a millisecond), not at its end
    assert time.monotonic() - t0 < 30.0


def test_the_wall_time_budget_projects_the_pace(monkeypatch):
    from adaptarm.simulation import continuous

    # 1e6 s of the paper's arm take about 30 min here (600 simulated s a second): the pace
    # after the first 500 evaluations projects that, and the run stops at once (it would
    # otherwise spend its 5e6 evaluations, about 3 min, first)
    monkeypatch.setattr(continuous, "PROJECT_AFTER_S", 0.0)
    d = _raw(simulation={"duration": 1e6, "output_dt": 1000.0, "max_wall_s": 60.0})
    text = _one_line_error(SimulationError, adaptarm.simulate, d)
    assert text.startswith("at the pace so far (t = ")
    assert "over simulation.max_wall_s = 60 s" in text
    d["simulation"].update(max_wall_s=1e9, max_evaluations=100_000)
    text = _one_line_error(SimulationError, adaptarm.simulate, d)
    assert text.startswith("at the pace so far (t = ")
    assert "over simulation.max_evaluations = 1e+05" in text


@pytest.mark.parametrize("value", [0.0, -1.0, float("inf"), "1h", True])
def test_the_wall_time_budget_must_be_positive_and_finite(value):
    text = _one_line_error(
        ScenarioError, adaptarm.load_scenario, _raw(simulation={"max_wall_s": value})
    )
    assert text.startswith("simulation.max_wall_s: must be")


def test_a_solver_failing_before_its_first_output_is_one_line():
    d = _raw(
        trajectory={"kind": "sines", "amplitude": [[1e300], [0.0]], "frequency": [[1.0], [1.0]]}
    )
    for k in ("q0", "qf", "tf"):
        d["trajectory"].pop(k)
    text = _one_line_error(SimulationError, adaptarm.simulate, d)
    assert text.startswith("integration failed on [0, 0.2] s")


# ------------------------------------------------------------------------------------ sweeps
def _sweep(runs=4, **kw):
    base = _raw(simulation={"mode": "sampled", "substeps": 1})
    return dict(dict(scenario=base, runs=runs, seed=0, chunk_size=2), **kw)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"runs": 10**12}, "sweep.runs: must be at most 1e+07, got 1e+12"),
        ({"runs": 10**12 + 0.5}, "sweep.runs: must be a whole number"),
        ({"runs": 10**7, "chunk_size": 1}, "sweep.chunk_size: 10000000 runs in chunks of 1 make"),
        ({"chunk_size": 10**9}, "sweep.chunk_size: must be at most 100000"),
        ({"worst": 10**6}, "sweep.worst: must be at most 50"),
    ],
)
def test_sweep_sizes_are_bounded_before_anything_is_drawn(change, message):
    from adaptarm.sweep import load_sweep

    text = _one_line_error(ScenarioError, load_sweep, _sweep(**change))
    assert text.startswith(message), text


def test_sweep_of_1e12_runs_from_the_command_line_is_one_line_and_leaves_nothing(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(f'base = "{adaptarm.paper.paper_scenario_path()}"\nruns = 1e12\n')
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and "sweep.runs: must be at most" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["s.toml"]


def test_a_failed_first_draw_names_the_run_and_its_inputs():
    from adaptarm.sweep import load_sweep

    spec = _sweep(vary={"controller.K": {"normal": [1.0, 5.0]}})  # seed 0: run 0 draws K[0] < 0
    text = _one_line_error(ScenarioError, load_sweep, spec)
    assert text.startswith("sweep: run 0 (controller.K = [")
    assert "is not a valid scenario: controller.K: must be positive definite" in text


def test_sweeps_plan_their_chunks_lazily(tmp_path, monkeypatch):
    import types

    from adaptarm import sweep

    monkeypatch.setattr(sweep, "PLAN_WINDOW", 2)
    spec = sweep.load_sweep(_sweep(runs=10, vary={"controller.gamma": {"uniform": [0.4, 0.6]}}))
    assert isinstance(spec.chunks(), types.GeneratorType)
    drawn, windows = [], []
    real_draw = sweep.draw_inputs
    monkeypatch.setattr(sweep, "draw_inputs", lambda s, i: drawn.append(i) or real_draw(s, i))

    class Recording:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def map_unordered(self, fn, payloads):
            assert not isinstance(payloads, (list, tuple))
            batch = list(payloads)
            windows.append(len(batch))
            assert len(drawn) <= 2 * 2 * len(windows)  # only this window's runs drawn so far
            for p in batch:
                yield fn(p)

    outcome = sweep.run_sweep(
        spec, tmp_path / "o", backend=Recording(), progress=False, plots=False
    )
    assert outcome.ran == 10 and windows == [2, 2, 1]


@pytest.mark.parametrize("size", [1, 3, 64, 65, 300])
def test_small_vector_checks_agree_with_numpy(size):
    # the value checks take a Python pass for small arrays and NumPy for large ones: both must
    # say what NumPy says, NaN and infinities included
    from adaptarm._checks import all_finite, all_positive, diagonal_matrix, filled

    rng = np.random.default_rng(size)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -1.0, 1e-300, -0.0])
    for trial in range(40):
        a = rng.uniform(0.1, 10.0, size)
        if trial % 2:
            a[rng.integers(size)] = specials[trial % specials.size]
        assert all_finite(a) == bool(np.isfinite(a).all())
        assert all_positive(a) == bool(np.isfinite(a).all() and (a > 0).all())
        assert all_finite(a.reshape(1, -1)) == all_finite(a)
    d = rng.uniform(-1.0, 1.0, size)
    np.testing.assert_array_equal(diagonal_matrix(d), np.diag(d))
    np.testing.assert_array_equal(filled(size, 2.5), np.full(size, 2.5))


def test_gain_checks_still_name_the_gain():
    from adaptarm.control.gains import gain_matrix
    from adaptarm.errors import ModelError

    with pytest.raises(ModelError, match="K must be finite"):
        gain_matrix("K", [1.0, np.nan], 2, definite=True)
    with pytest.raises(ModelError, match="K must be positive definite, has eigenvalue 0"):
        gain_matrix("K", [1.0, 0.0], 2, definite=True)
    with pytest.raises(ModelError, match="Ki must be positive semidefinite, has eigenvalue -1"):
        gain_matrix("Ki", [[1.0, 0.0], [0.0, -1.0]], 2, definite=False)
    np.testing.assert_array_equal(gain_matrix("Ki", 0.0, 2, definite=False), np.zeros((2, 2)))
    np.testing.assert_array_equal(gain_matrix("K", 3.0, 2, definite=True), 3.0 * np.eye(2))


# ------------------------------------------------------------------------------ input files
#: paths that are not readable regular files, and what the one-line error says of each
REASONS = {"symlink-loop": "too many levels of symbolic links", "long-name": "name too long"}


def _special_file(tmp_path, kind):
    if kind == "symlink-loop":
        p = tmp_path / "input.toml"
        p.symlink_to(p)
    else:
        p = tmp_path / ("x" * 300 + ".toml")
    return p


ENTRIES = {
    "run": lambda p, out: ["run", str(p), "--out", str(out)],
    "sweep": lambda p, out: ["sweep", str(p), "--out", str(out)],
    "compare": lambda p, out: ["compare", str(p), "--out", str(out)],
}


@pytest.mark.parametrize("kind", sorted(REASONS))
@pytest.mark.parametrize("command", sorted(ENTRIES))
def test_input_files_that_cannot_be_opened_are_one_line_errors(tmp_path, capsys, kind, command):
    p = _special_file(tmp_path, kind)
    out = tmp_path / "out"
    status = main(ENTRIES[command](p, out))
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("adaptarm: error: ") and str(p) in err
    assert REASONS[kind] in err and "Traceback" not in err and not out.exists()
    what = {"run": "scenario file", "sweep": "sweep file", "compare": "suite file"}[command]
    assert what in err, err


@pytest.mark.parametrize("kind", sorted(REASONS))
def test_urdf_files_that_cannot_be_opened_are_model_errors(tmp_path, kind):
    from adaptarm.models import from_urdf

    p = _special_file(tmp_path, kind)
    with pytest.raises(ModelError, match="URDF file") as exc:
        from_urdf(p)
    assert "\n" not in str(exc.value) and str(p) in str(exc.value)
    assert REASONS[kind] in str(exc.value)


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_a_device_given_as_an_input_file_is_refused_without_reading_it(tmp_path, kind):
    """A FIFO with no writer blocks a reader for ever, /dev/zero never ends (read, it would
    take all the memory): each loader refuses them at once. Run in a child process, with a
    memory bound and a generous timeout (a blocked read in C++ holds the GIL)."""
    if kind == "fifo":
        path, what = tmp_path / "input.toml", "a named pipe"
        os.mkfifo(path)
    else:
        path, what = "/dev/zero", "a character device"
    code = textwrap.dedent(f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
        import adaptarm
        from adaptarm.compare import load_suite
        from adaptarm.models import from_urdf
        from adaptarm.sweep import load_sweep
        for load in (adaptarm.load_scenario, load_sweep, load_suite, from_urdf):
            try:
                load({str(path)!r})
            except adaptarm.AdaptarmError as exc:
                print(type(exc).__name__, exc)
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert done.returncode == 0, done.stderr[-500:]
    lines = done.stdout.splitlines()
    assert len(lines) == 4
    assert all(f"is not a regular file ({what}): {path}" in x for x in lines), lines
    assert lines[0].startswith("ScenarioError scenario file")
    assert lines[1].startswith("ScenarioError sweep file")
    assert lines[3].startswith("ModelError URDF file")


def test_an_input_file_larger_than_the_bound_is_refused_saying_the_bound(tmp_path):
    from adaptarm.scenario import TOML_LIMIT

    p = tmp_path / "big.toml"
    p.write_text("# " + "x" * TOML_LIMIT + "\n")
    with pytest.raises(ScenarioError, match=r"scenario file is larger than 4 MiB") as exc:
        adaptarm.load_scenario(p)
    assert str(p) in str(exc.value)
