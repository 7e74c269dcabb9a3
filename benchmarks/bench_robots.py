"""Per-call cost of the URDF pieces, per built-in robot: a table on stdout.

    PYTHONPATH=src python benchmarks/bench_robots.py [--repeat N]

Columns: model build (URDF parse + per-row base parameters; first build, uncached), the
row-decoupled regressor Psi (three Pinocchio regressor calls, polarisation identity), the
Pinocchio plant's q'' (ABA) and the MuJoCo plant's q'' (mj_forward), and one closed-loop
right-hand side (adaptive law + Pinocchio plant), in microseconds per call (best of 5 runs).
"""

from __future__ import annotations

import argparse
import time
import timeit

import numpy as np


def _per_call_us(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000, help="calls per timing run")
    args = ap.parse_args(argv)

    import pinocchio  # noqa: F401  (imported first so that its import time is not counted)

    from adaptarm.control import AdaptiveController
    from adaptarm.models.robots import BUILTIN_ROBOTS, urdf_path
    from adaptarm.models.urdf import UrdfRobot, _load_pinocchio_model, _lock_joints
    from adaptarm.plants.mujoco import MujocoPlant
    from adaptarm.plants.pinocchio import PinocchioPlant
    from adaptarm.simulation.continuous import closed_loop_rhs
    from adaptarm.trajectories import Cubic

    print(f"{'robot':<16} {'n':>2} {'p':>4} {'build ms':>9} {'Psi us':>8} {'ABA us':>8} "
          f"{'MuJoCo us':>9} {'rhs us':>8}")
    for name, (_, locked, _) in BUILTIN_ROBOTS.items():
        path = urdf_path(name)
        t0 = time.perf_counter()
        robot = UrdfRobot(_lock_joints(_load_pinocchio_model(path), locked, path), source=path,
                          locked_joints=locked)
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
        print(f"{name:<16} {n:>2} {robot.n_parameters:>4} {build_ms:>9.1f} "
              f"{_per_call_us(lambda: robot.regressor(q, qd, qr_d, qr_dd), k):>8.1f} "
              f"{_per_call_us(lambda: pp.acceleration(0.0, q, qd, tau), k):>8.1f} "
              f"{_per_call_us(lambda: mj.acceleration(0.0, q, qd, tau), k):>9.1f} "
              f"{_per_call_us(lambda: rhs(0.5, y), k):>8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
