"""URDF robots in the compiled loop: the compiled sampled loop (Featherstone recursions of
adaptarm.models.kernels_urdf) and the Python sampled loop (Pinocchio's ABA and regressor, the
ground truth) give the same whole Result; the capability rules; the real-time step; batches;
one compiled loop for every robot, cached on disk."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

import adaptarm  # noqa: E402
from adaptarm.jit.capability import supports  # noqa: E402
from adaptarm.models import get_model  # noqa: E402
from adaptarm.models.kernels import kernels_for  # noqa: E402
from adaptarm.plants.pinocchio import PinocchioPlant  # noqa: E402
from adaptarm.scenario import build, build_sensor, load_scenario, read_toml  # noqa: E402
from test_engines_agree import assert_results_agree  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = 1e-10


def _sampled(raw, duration, output_dt=1e-3, substeps=1):
    raw = copy.deepcopy(raw)
    sim = raw.setdefault("simulation", {})
    for key in ("method", "rtol", "atol", "max_evaluations"):
        sim.pop(key, None)
    sim.update(
        mode="sampled", duration=duration, rate_hz=1000.0, substeps=substeps, output_dt=output_dt
    )
    return raw


def _both(raw):
    py = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="python")))
    co = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="compiled")))
    assert py.solver["engine"] == "python" and co.solver["engine"] == "compiled"
    return co, py


def _ur5(**plant):
    raw = read_toml(EXAMPLES / "ur5.toml")
    raw["plant"] = dict(raw["plant"], engine="pinocchio", **plant)
    return raw


@pytest.mark.slow
def test_a_5_s_panda_run_is_the_same_compiled_and_in_python():
    raw = _sampled(read_toml(EXAMPLES / "panda.toml"), 5.0)
    o = build(load_scenario(raw))
    # the Pinocchio plant, its torque limited to the URDF's efforts (the robot's default)
    assert isinstance(getattr(o.plant, "plant", o.plant), PinocchioPlant)
    np.testing.assert_array_equal(o.plant.torque_limit, o.model.torque_limits)
    assert supports(o.plant, o.controller) is None
    co, py = _both(raw)
    assert co.t.size == 5001
    assert np.abs(py.e).max() > 1e-3  # a real transient, not a run at rest
    assert_results_agree(co, py, tol=TOL)


OPTIONS = {
    # the UR5 example as it is: plant friction and armature, controller friction columns
    "friction-columns": {},
    # a rigid controller on a plant with friction and armature (the plant's own arrays)
    "rigid-controller": {"controller": {"friction": False}},
    "faults": {
        "plant": {
            "torque_limit": [60.0] * 6,
            "disturbance": {"kind": "sine", "amplitude": [1.0] * 6, "frequency": 2.0},
            "input_scaling_change": {
                "kind": "step",
                "at": 0.25,
                "to": [0.5, 1.0, 0.6, 1.0, 0.4, 1.2],
            },
        },
        "controller": {"friction": False},
    },
    "sigma-anti-windup": {
        "plant": {"torque_limit": [60.0] * 6},
        "controller": {"robust": {"kind": "sigma", "sigma": 0.1}, "anti_windup": "conditional"},
    },
    "computed-torque": {
        "controller": {
            "law": "computed-torque",
            "friction": False,
            "Kp": 100.0,
            "Kv": 20.0,
            "K": None,
            "gamma": None,
            "initial_parameter_scale": None,
            "model_parameters": None,
        }
    },
    "sensor": {
        "plant": {"noise": {"position": 1e-4, "velocity": 1e-3, "seed": 3}, "delay_samples": 1}
    },
}


def _merge(raw, extra):
    out = copy.deepcopy(raw)
    for sec, vals in extra.items():
        for k, v in vals.items():
            if v is None:
                out[sec].pop(k, None)
            else:
                out[sec][k] = v
    if out["controller"].get("law") == "computed-torque":
        out["controller"] = {
            k: v
            for k, v in out["controller"].items()
            if k in ("law", "Kp", "Kv", "filter", "friction")
        }
        out["controller"].pop("filter", None)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", list(OPTIONS))
def test_faults_friction_and_robust_laws_on_a_ur5_are_the_same_compiled_and_in_python(name):
    raw = _sampled(_merge(_ur5(), OPTIONS[name]), 0.5)
    scn = load_scenario(raw)
    o = build(scn)
    assert supports(o.plant, o.controller, build_sensor(scn)) is None
    co, py = _both(raw)
    assert_results_agree(co, py, tol=TOL)


def test_a_locked_joint_robot_with_a_projection_law_is_the_same_compiled_and_in_python():
    # the Panda's URDF with its fingers and also joint 7 locked (a reduced model, 6 joints)
    from adaptarm.models.robots import urdf_path

    raw = _sampled(read_toml(EXAMPLES / "panda.toml"), 0.3)
    raw["robot"] = {
        "urdf": urdf_path("panda"),
        "locked_joints": ["panda_finger_joint1", "panda_finger_joint2", "panda_joint7"],
    }
    for key in ("input_scaling", "initial_q"):
        raw["plant"][key] = raw["plant"][key][:6]
    raw["controller"]["input_scaling_estimate"] = [1.0] * 6
    raw["controller"]["K"] = raw["controller"]["K"][:6]
    raw["trajectory"]["q0"] = raw["trajectory"]["q0"][:6]
    raw["trajectory"]["qf"] = raw["trajectory"]["qf"][:6]
    P = build(load_scenario(raw)).model.parameters
    raw["controller"]["robust"] = {
        "kind": "projection",
        "lower": (-3 * np.abs(P) - 1).tolist(),
        "upper": (3 * np.abs(P) + 1).tolist(),
    }
    co, py = _both(raw)
    assert co.q.shape[1] == 6
    assert_results_agree(co, py, tol=TOL)


def test_the_mujoco_plant_and_a_subclass_of_the_pinocchio_plant_stay_python_only():
    raw = _ur5()
    raw["plant"]["engine"] = "mujoco"
    o = build(load_scenario(raw))
    assert "declares no compiled kernels" in supports(o.plant, o.controller)

    class Stiffer(PinocchioPlant):
        def acceleration(self, t, q, qd, tau):
            return super().acceleration(t, q, qd, tau) - q

    robot = get_model("ur5")
    law = build(load_scenario(_ur5())).controller
    assert "has no compiled kernels" in supports(Stiffer(robot, np.ones(6)), law)
    # a controller of another robot cannot share the loop's geometry with this plant
    other = build(load_scenario(read_toml(EXAMPLES / "panda.toml"))).controller
    assert supports(PinocchioPlant(robot, np.ones(6)), other) is not None


def test_the_urdf_kernel_set_is_one_module_for_every_robot():
    a, b = kernels_for(get_model("ur5")), kernels_for(get_model("panda"))
    assert a.module == b.module == "adaptarm.models.kernels_urdf"
    ur5, panda = get_model("ur5"), get_model("panda")
    assert a.geometry_key(a.geometry(ur5)) != b.geometry_key(b.geometry(panda))
    ga, gb = a.geometry(get_model("ur5")), a.geometry(get_model("ur5"))
    assert a.geometry_key(ga) == a.geometry_key(gb)
    assert ga.M is not gb.M  # each geom has work arrays of its own


@pytest.mark.slow
def test_a_batch_of_urdf_runs_on_threads_equals_the_runs_alone():
    from adaptarm.batch import run_batch

    base = _sampled(read_toml(EXAMPLES / "panda.toml"), 0.3, output_dt=0.01)
    runs = []
    for k in range(4):
        r = copy.deepcopy(base)
        A = np.array(r["plant"]["input_scaling"])
        r["plant"]["input_scaling"] = (A * (0.8 + 0.1 * k)).tolist()
        runs.append(r)
    rows = run_batch(runs, parallel=True)
    assert all(row["engine"] == "compiled" and row["status"] == "ok" for row in rows)
    for r, row in zip(runs, rows, strict=True):
        alone = adaptarm.simulate(dict(r, simulation=dict(r["simulation"], engine="python")))
        m = alone.metrics()
        np.testing.assert_allclose(
            [row[f"rms_error_{i + 1}"] for i in range(7)], m["rms_error"], rtol=1e-9, atol=0
        )


def test_the_realtime_controller_on_the_panda_runs_the_compiled_step_as_the_python_step():
    from adaptarm.realtime import Controller

    scn = read_toml(EXAMPLES / "panda.toml")
    fast = Controller.from_scenario(scn)
    slow = Controller.from_scenario(scn)
    assert fast._fast is not None
    slow._fast = None  # the Python step (Pinocchio's regressor)
    rng = np.random.default_rng(1)
    q0 = np.array(scn["trajectory"]["q0"])
    for k in range(200):
        t = k * 1e-3
        q = q0 + 0.05 * np.sin(3 * t + np.arange(7)) + 1e-3 * rng.normal(size=7)
        qd = 0.15 * np.cos(3 * t + np.arange(7)) + 1e-2 * rng.normal(size=7)
        a, b = fast.step(t, q, qd), slow.step(t, q, qd)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11 * np.abs(b).max())
    np.testing.assert_allclose(fast.P_hat, slow.P_hat, rtol=1e-11, atol=1e-12)


@pytest.mark.slow
def test_a_second_process_pays_no_compilation_for_another_robot(tmp_path):
    # this process compiles (or loads) the URDF loop for the Panda; a new process running
    # the UR5 then loads every function from the disk cache: one loop serves every robot
    raw = _sampled(read_toml(EXAMPLES / "panda.toml"), 0.01)
    raw["simulation"]["engine"] = "compiled"
    adaptarm.simulate(raw)
    code = textwrap.dedent(f"""
        import copy, adaptarm
        from adaptarm.scenario import read_toml
        from adaptarm.simulation.compiled.engine import loop_module
        from adaptarm.models.kernels import kernels_for
        from adaptarm.models import get_model
        raw = read_toml({str(EXAMPLES / "ur5.toml")!r})
        raw["plant"]["engine"] = "pinocchio"
        raw["controller"]["friction"] = False
        for k in ("rtol", "atol"):
            raw["simulation"].pop(k, None)
        raw["simulation"].update(mode="sampled", duration=0.01, engine="compiled")
        adaptarm.simulate(raw)
        mod = loop_module(kernels_for(get_model("ur5")))
        st = mod.sample_loop.stats
        print(sum(st.cache_hits.values()), sum(st.cache_misses.values()))
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    hits, misses = map(int, out.stdout.split()[-2:])
    assert hits >= 1 and misses == 0
    assert "compiling the closed loop" not in out.stderr
