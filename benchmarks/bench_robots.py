"""Per-call cost of the URDF pieces, per built-in robot: a table on stdout.

    PYTHONPATH=src python benchmarks/bench_robots.py [--repeat N]
    PYTHONPATH=src python benchmarks/bench_robots.py --loop [--sweep] [--repeat N]

With ``--loop``: the URDF robots in the compiled loop instead (the Panda; min of N runs):
the 10 s run at 1 kHz through ``adaptarm.simulate`` (compiled, and the Python loop once),
one controller step inside the compiled loop against the three Pinocchio regressor calls it
replaces (same run), ``realtime.Controller.step`` compiled and in Python, the model build
(``from_urdf`` with the base-parameter reduction, uncached), the cold compile of the URDF loop
(a fresh cache folder, in a new process) and the first run of a new URDF robot in a new process
with the cache filled; with ``--sweep`` also the 1,000-run Panda sweep of 5 s runs
(examples/sweeps/panda.toml) on the machine's cores, once.

Columns: model build (URDF parse + per-row base parameters; first build, uncached), the
row-decoupled regressor Psi (three Pinocchio regressor calls, polarisation identity), the
Pinocchio plant's q'' (ABA) and the MuJoCo plant's q'' (mj_forward), and one closed-loop
right-hand side (adaptive law + Pinocchio plant), in microseconds per call (best of 5 runs).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
import timeit
from pathlib import Path

import numba
import numpy as np


def _per_call_us(fn, number: int, timer=time.perf_counter) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5, timer=timer)) / number * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000, help="calls per timing run")
    ap.add_argument("--loop", action="store_true", help="the compiled-loop table (module doc)")
    ap.add_argument("--sweep", action="store_true", help="with --loop: the 1,000-run sweep")
    args = ap.parse_args(argv)
    if args.loop:
        return main_loop(args.repeat, args.sweep)

    import pinocchio  # noqa: F401  (imported first so that its import time is not counted)

    from adaptarm.control import AdaptiveController
    from adaptarm.models.robots import BUILTIN_ROBOTS, urdf_path
    from adaptarm.models.urdf import UrdfRobot, _load_pinocchio_model, _lock_joints
    from adaptarm.plants.mujoco import MujocoPlant
    from adaptarm.plants.pinocchio import PinocchioPlant
    from adaptarm.simulation.continuous import closed_loop_rhs
    from adaptarm.trajectories import Cubic

    print(
        f"{'robot':<16} {'n':>2} {'p':>4} {'build ms':>9} {'Psi us':>8} {'ABA us':>8} "
        f"{'MuJoCo us':>9} {'rhs us':>8}"
    )
    for name, (_, locked, _) in BUILTIN_ROBOTS.items():
        path = urdf_path(name)
        t0 = time.perf_counter()
        robot = UrdfRobot(
            _lock_joints(_load_pinocchio_model(path), locked, path),
            source=path,
            locked_joints=locked,
        )
        build_ms = (time.perf_counter() - t0) * 1e3
        n = robot.dof
        rng = np.random.default_rng(0)
        q, qd, qr_d, qr_dd, tau = (rng.normal(size=n) for _ in range(5))
        A = rng.uniform(0.4, 1.6, n)
        pp = PinocchioPlant(robot, A)
        mj = MujocoPlant(robot, A)
        ctrl = AdaptiveController(robot, K=10.0, Gamma=1.0, P_hat0=0.5 * robot.parameters)
        traj = Cubic(np.zeros(n), np.ones(n), 1.0)
        rhs = closed_loop_rhs(pp, ctrl, traj)
        y = np.concatenate((q, qd, ctrl.initial_state()))
        k = args.repeat
        print(
            f"{name:<16} {n:>2} {robot.n_parameters:>4} {build_ms:>9.1f} "
            f"{_per_call_us(lambda: robot.regressor(q, qd, qr_d, qr_dd), k):>8.1f} "  # noqa: B023
            f"{_per_call_us(lambda: pp.acceleration(0.0, q, qd, tau), k):>8.1f} "  # noqa: B023
            f"{_per_call_us(lambda: mj.acceleration(0.0, q, qd, tau), k):>9.1f} "  # noqa: B023
            f"{_per_call_us(lambda: rhs(0.5, y), k):>8.1f}"  # noqa: B023
        )
    return 0


# ----------------------------------------------------------------------- the compiled loop
ROOT = Path(__file__).resolve().parents[1]

_NEW_PROCESS = textwrap.dedent("""
    import sys, time
    import adaptarm, adaptarm.runner, adaptarm.simulation.compiled.engine, numba, pinocchio
    from adaptarm.scenario import read_toml
    raw = read_toml(sys.argv[1])
    raw["plant"]["engine"] = "pinocchio"
    for k in ("method", "rtol", "atol", "max_evaluations"):
        raw["simulation"].pop(k, None)
    raw["simulation"].update(mode="sampled", duration=0.01, substeps=1, engine="compiled")
    t1 = time.perf_counter()
    adaptarm.simulate(raw)
    t2 = time.perf_counter()
    adaptarm.simulate(raw)
    t3 = time.perf_counter()
    print(t2 - t1 - (t3 - t2))
""")


def _first_run_seconds(toml: Path, cache: str | None) -> float:
    """Time of the first compiled run in a new process (imports done) less that of the second:
    what the compile, or loading it from the disk cache, costs."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    if cache is not None:
        env["ADAPTARM_CACHE_DIR"] = cache
    out = subprocess.run(
        [sys.executable, "-c", _NEW_PROCESS, str(toml)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return float(out.split()[-1])


def _panda(duration: float, engine: str, output_dt: float = 0.01) -> dict:
    from adaptarm.scenario import read_toml

    raw = read_toml(ROOT / "examples" / "panda.toml")
    for key in ("method", "rtol", "atol", "max_evaluations"):
        raw["simulation"].pop(key, None)
    raw["simulation"].update(
        mode="sampled",
        duration=duration,
        rate_hz=1000.0,
        substeps=1,
        output_dt=output_dt,
        engine=engine,
    )
    return raw


def _step_harness(mod):
    """A compiled loop of ``reps`` controller steps of the bound step module ``mod`` (a new state
    each call), and one of ``reps`` calls of the three Pinocchio regressors' worth of work
    is timed from Python."""
    step = mod.loop_controller_step

    @numba.njit
    def steps(
        q,
        qd,
        q_d,
        qd_d,
        qdd_d,
        z,
        P_hat,
        x_f,
        geom,
        L,
        e,
        ed,
        r,
        qr_d,
        qr_dd,
        a,
        Psi,
        tau,
        dz,
        dP_hat,
        dx_f,
        reps,
    ):
        for _ in range(reps):
            q[0] += 1e-9
            step(
                q,
                qd,
                q_d,
                qd_d,
                qdd_d,
                z,
                P_hat,
                x_f,
                geom,
                L,
                e,
                ed,
                r,
                qr_d,
                qr_dd,
                a,
                Psi,
                tau,
                dz,
                dP_hat,
                dx_f,
            )

    return steps


def main_loop(repeat: int, sweep: bool) -> int:
    import pinocchio as pin

    import adaptarm
    from adaptarm.control.compiled import step_module
    from adaptarm.models.kernels import kernels_for, pack_geometry
    from adaptarm.models.robots import BUILTIN_ROBOTS, urdf_path
    from adaptarm.models.urdf import UrdfRobot, _load_pinocchio_model, _lock_joints
    from adaptarm.realtime import Controller
    from adaptarm.scenario import build, load_scenario

    rows = []
    # the 10 s run: wall time and CPU time of this process (min of 5; the machine is shared)
    for dt in (0.01, 1e-3):
        raw = _panda(10.0, "compiled", dt)
        scn = load_scenario(raw)
        adaptarm.simulate(scn)  # compiled (or loaded) once
        t_c = min(_timed(lambda: adaptarm.simulate(scn)) for _ in range(5))  # noqa: B023
        c_c = min(_timed(lambda: adaptarm.simulate(scn), time.process_time) for _ in range(5))  # noqa: B023
        slow = load_scenario(_panda(10.0, "python", dt))
        t_py = _timed(lambda: adaptarm.simulate(slow))  # noqa: B023
        rows.append(
            (
                f"Panda 10 s @ 1 kHz, 1 RK4 substep, adaptive, output every {dt:g} s "
                "(adaptarm.simulate; wall / CPU)",
                f"{t_c:.3f} / {c_c:.3f} s",
                f"{t_py:.2f} s (Python loop, wall)",
                "< 0.3 s",
            )
        )
    raw = _panda(10.0, "compiled")
    scn = load_scenario(raw)

    # one controller step in the compiled loop vs the three Pinocchio regressor calls
    objs = build(scn)
    law, robot = objs.controller, objs.model
    n, p, m = law.dof, law.n_parameters, law.n_states
    mod = step_module(kernels_for(robot))
    geom = pack_geometry(kernels_for(robot).geometry(robot))
    steps = _step_harness(mod)
    x = law.initial_state()
    rng = np.random.default_rng(0)
    q, qd, q_d, qd_d, qdd_d = (rng.normal(size=n) for _ in range(5))
    bufs = [np.empty(n) for _ in range(6)]
    args = (
        q,
        qd,
        q_d,
        qd_d,
        qdd_d,
        x[:n].copy(),
        x[n : n + p].copy(),
        x[n + p :].copy(),
        geom,
        law.arrays(),
        *bufs,
        np.empty((n, p)),
        np.empty(n),
        np.empty(n),
        np.empty(p),
        np.empty(m - n - p),
    )
    steps(*args, 10)
    k = max(repeat, 1000)
    t_step = min(_timed(lambda: steps(*args, k)) for _ in range(5)) / k
    c_step = min(_timed(lambda: steps(*args, k), time.process_time) for _ in range(5)) / k
    model, data = robot.pin_model, robot.pin_model.createData()
    cfg = robot.coordinates(q)
    z = np.zeros(n)

    def three():
        pin.computeJointTorqueRegressor(model, data, cfg, z, qdd_d)
        pin.computeJointTorqueRegressor(model, data, cfg, qd + qd_d, z)
        pin.computeJointTorqueRegressor(model, data, cfg, qd - qd_d, z)

    t_pin = _per_call_us(three, k) * 1e-6
    c_pin = _per_call_us(three, k, time.process_time) * 1e-6
    rows.append(
        (
            "Panda: one controller step inside the compiled loop (wall / CPU)",
            f"{t_step * 1e6:.1f} / {c_step * 1e6:.1f} us",
            f"{t_pin * 1e6:.1f} / {c_pin * 1e6:.1f} us (3 Pinocchio regressors)",
            f"<= 2x ({t_step / t_pin:.2f}x / {c_step / c_pin:.2f}x)",
        )
    )

    # the real-time step
    fast = Controller.from_scenario(raw)
    slow = Controller.from_scenario(raw)
    slow._fast = None
    qq = np.array(raw["trajectory"]["q0"], float)
    vv = np.zeros(n)
    for c in (fast, slow):
        c.step(0.0, qq, vv)
    clock = {"t": 0.0}

    def rt(c):
        clock["t"] += 1e-3
        c.step(clock["t"], qq, vv)

    t_rt = _per_call_us(lambda: rt(fast), k)
    c_rt = _per_call_us(lambda: rt(fast), k, time.process_time)
    clock["t"] = 0.0
    t_rt_py = _per_call_us(lambda: rt(slow), max(k // 10, 100))
    rows.append(
        (
            "Panda: realtime.Controller.step (wall / CPU)",
            f"{t_rt:.1f} / {c_rt:.1f} us",
            f"{t_rt_py:.1f} us (Python step, wall)",
            "< 12 us",
        )
    )

    # model build and compile
    name = "panda"
    path = urdf_path(name)
    locked = BUILTIN_ROBOTS[name][1]

    def build_robot():
        UrdfRobot(
            _lock_joints(_load_pinocchio_model(path), locked, path),
            source=path,
            locked_joints=locked,
        )

    t_build = min(_timed(build_robot) for _ in range(3))
    rows.append(
        (
            "Panda: model build (from_urdf, base parameters; uncached)",
            f"{t_build * 1e3:.0f} ms",
            "",
            "",
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        cold = _first_run_seconds(ROOT / "examples" / "panda.toml", tmp)
    new = _first_run_seconds(ROOT / "examples" / "xarm7.toml", None)
    rows.append(
        (
            "URDF loop: cold compile (new process, empty cache)",
            f"{cold:.1f} s",
            "",
            "once per kernel set",
        )
    )
    rows.append(
        (
            "URDF loop: first run of another URDF robot, xArm7 (new process, cache filled)",
            f"{new:.2f} s",
            "",
            "no compile (cache load)",
        )
    )

    if sweep:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "adaptarm",
                    "sweep",
                    str(ROOT / "examples" / "sweeps" / "panda.toml"),
                    "--out",
                    os.path.join(tmp, "out"),
                    "--no-plots",
                    "--no-progress",
                ],
                env=env,
                check=True,
                capture_output=True,
            )
            t_sweep = time.perf_counter() - t0
        rows.append(
            (
                f"Panda sweep: 1,000 runs of 5 s on {os.cpu_count()} cores (adaptarm sweep)",
                f"{t_sweep:.0f} s",
                "",
                "< 120 s",
            )
        )

    head = ("benchmark (min of N)", "compiled", "reference", "target")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(4)]

    def line(r):
        cells = (str(c).ljust(w) for c, w in zip(r, widths, strict=True))
        return "| " + " | ".join(cells) + " |"

    print(line(head))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print(line(r))
    return 0


def _timed(fn, clock=time.perf_counter) -> float:
    t0 = clock()
    fn()
    return clock() - t0


if __name__ == "__main__":
    raise SystemExit(main())
