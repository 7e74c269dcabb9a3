"""Compiled URDF kernels (adaptarm.models.urdf_kernels) against Pinocchio, per robot: a table.

    PYTHONPATH=src python benchmarks/bench_urdf_kernels.py [--repeat N] [--robots a,b]
        [--no-compile]

First the Numba compile of the kernels, once (one compiled signature serves every robot):
cold (a fresh, empty cache directory, in a subprocess) and cached (the on-disk cache loaded by a
new process). Then per robot: model build (``from_urdf``: URDF parse and per-row base
parameters, uncached), kernel packing (``kernel_arrays``), and per-call times in microseconds
(best of 5 runs):

- ``Psi k``: the regressor kernel called in a compiled loop (``regressor_entries``: the p
  non-zero entries of Psi); ``step k``: the same plus Psi P_hat and Psi^T r, what a controller
  step needs of the model; ``3 reg pin``: the three ``computeJointTorqueRegressor`` calls the
  kernel replaces, from Python, in the same run; ``ratio`` = step k / 3 reg pin (target <= 2);
  ``Psi py``: ``UrdfRobot.regressor`` (Pinocchio, Python);
- ``D k`` / ``crba``: the mass-matrix kernel in a compiled loop / Pinocchio's crba from Python;
- ``FD k`` / ``aba``: forward dynamics (CRBA + RNEA + the LDL^T solve of the plant kernel
  :func:`adaptarm.plants.dynamics.urdf_acceleration`) in a compiled loop / Pinocchio's aba
  from Python; ``FD py``: the kernel called from Python (dispatch included).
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

import numba
import numpy as np

EXTRA = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", ()),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", ()),
    "so100": ("so_arm_description/urdf/so100.urdf", ()),
    "talos-left-arm": ("talos_data/robots/talos_left_arm.urdf", ("gripper_left_joint",)),
    "allegro": ("allegro_hand_description/urdf/allegro_left_hand.urdf", ()),
    "baxter": (
        "baxter_description/urdf/baxter.urdf",
        ("head_pan", "r_gripper_l_finger_joint", "r_gripper_r_finger_joint"),
    ),
}

_COMPILE_SNIPPET = textwrap.dedent("""
    import time, numpy as np
    t0 = time.perf_counter()
    from adaptarm.models import get_model, urdf_kernels as K
    from adaptarm.plants.dynamics import urdf_acceleration_jit as FD
    r = get_model("double-pendulum"); a = K.kernel_arrays(r); n = r.dof
    z = np.zeros(n); D = np.empty((n, n)); Psi = np.empty((n, r.parameters.size))
    t1 = time.perf_counter()
    K.mass_matrix(z, a, D); K.coriolis_matrix(z, z, a, D); K.gravity(z, a, z.copy())
    K.bias(z, z, a, z.copy()); K.regressor(z, z, z, z, a, Psi)
    K.regressor_entries(z, z, z, z, a, np.empty(r.parameters.size))
    FD(z, z, z, False, z[:0], np.zeros((n, 3), dtype=np.int64), 0.05, a, z.copy())
    print(time.perf_counter() - t1)
""")


def _compile_seconds(cache_dir: str | None) -> float:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", _COMPILE_SNIPPET],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return float(out.split()[-1])


def _per_call_us(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def _loops():
    from adaptarm.models import urdf_kernels as K
    from adaptarm.plants.dynamics import urdf_acceleration_jit as FD

    @numba.njit
    def psi_loop(q, qd, qr_d, qr_dd, arrays, out, reps):
        for _ in range(reps):
            q[0] += 1e-9  # a new state every call
            K.regressor_entries(q, qd, qr_d, qr_dd, arrays, out)

    @numba.njit
    def step_loop(q, qd, qr_d, qr_dd, P_hat, r, arrays, psi, y, grad, reps):
        rows = arrays.psi_rows
        for _ in range(reps):
            q[0] += 1e-9
            K.regressor_entries(q, qd, qr_d, qr_dd, arrays, psi)
            for i in range(y.shape[0]):
                y[i] = 0.0
            for c in range(psi.shape[0]):  # Psi P_hat and Psi^T r from the non-zero entries
                y[rows[c]] += psi[c] * P_hat[c]
                grad[c] = psi[c] * r[rows[c]]

    @numba.njit
    def mass_loop(q, arrays, out, reps):
        for _ in range(reps):
            q[0] += 1e-9
            K.mass_matrix(q, arrays, out)

    @numba.njit
    def fd_loop(q, qd, u, fric_P, fric_cols, arrays, out, reps):
        for _ in range(reps):
            q[0] += 1e-9
            FD(q, qd, u, False, fric_P, fric_cols, 0.05, arrays, out)

    return psi_loop, step_loop, mass_loop, fd_loop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000, help="calls per timing run")
    ap.add_argument("--robots", default="", help="comma-separated subset (default: all)")
    ap.add_argument("--no-compile", action="store_true", help="skip the compile timings")
    args = ap.parse_args(argv)

    import pinocchio as pin

    from adaptarm.models import urdf_kernels as K
    from adaptarm.models.robots import BUILTIN_ROBOTS, robots_directory, urdf_path
    from adaptarm.models.urdf import UrdfRobot, _load_pinocchio_model, _lock_joints
    from adaptarm.plants.dynamics import urdf_acceleration_jit as FD

    if not args.no_compile:
        with tempfile.TemporaryDirectory() as tmp:
            cold = _compile_seconds(tmp)
        cached = _compile_seconds(None)
        print(
            f"kernel compile (all kernels, one signature for every robot): cold {cold:.1f} s, "
            f"cached {cached:.2f} s"
        )

    robots = {name: (urdf_path(name), locked) for name, (_, locked, _) in BUILTIN_ROBOTS.items()}
    folder = robots_directory()
    robots.update(
        {name: (os.path.join(folder, rel), locked) for name, (rel, locked) in EXTRA.items()}
    )
    if args.robots:
        robots = {k: robots[k] for k in args.robots.split(",")}

    psi_loop, step_loop, mass_loop, fd_loop = _loops()
    k = args.repeat
    print(
        f"{'robot':<16} {'n':>2} {'p':>4} {'build ms':>9} {'pack ms':>8} {'Psi k':>6} "
        f"{'step k':>6} {'3 reg pin':>9} {'ratio':>5} {'Psi py':>6} {'D k':>5} {'crba':>5} "
        f"{'FD k':>5} {'aba':>5} {'FD py':>5}"
    )
    for name, (path, locked) in robots.items():
        t0 = time.perf_counter()
        robot = UrdfRobot(
            _lock_joints(_load_pinocchio_model(path), locked, path),
            source=path,
            locked_joints=locked,
        )
        build_ms = (time.perf_counter() - t0) * 1e3
        t0 = time.perf_counter()
        arrays = K.kernel_arrays(robot)
        pack_ms = (time.perf_counter() - t0) * 1e3
        n, p = robot.dof, robot.parameters.size
        rng = np.random.default_rng(0)
        q, qd, qr_d, qr_dd, u, r = (rng.normal(size=n) for _ in range(6))
        fric_P, fric_cols = np.zeros(0), np.zeros((n, 3), dtype=np.int64)  # rigid
        psi, grad, y, P_hat = np.empty(p), np.empty(p), np.empty(n), robot.parameters.copy()
        D, out = np.empty((n, n)), np.empty(n)
        # warm up (the loops compile once for the first robot)
        psi_loop(q, qd, qr_d, qr_dd, arrays, psi, 1)
        step_loop(q, qd, qr_d, qr_dd, P_hat, r, arrays, psi, y, grad, 1)
        mass_loop(q, arrays, D, 1)
        fd_loop(q, qd, u, fric_P, fric_cols, arrays, out, 1)
        m, d = robot.pin_model, robot.pin_model.createData()
        cfg, zero = robot.coordinates(q), np.zeros(n)
        qp, qm = qd + qr_d, qd - qr_d

        def three_regs():
            pin.computeJointTorqueRegressor(m, d, cfg, zero, qr_dd)  # noqa: B023
            pin.computeJointTorqueRegressor(m, d, cfg, qp, zero)  # noqa: B023
            pin.computeJointTorqueRegressor(m, d, cfg, qm, zero)  # noqa: B023

        inner = 200
        outer = k // inner + 1
        t_psi = (
            _per_call_us(
                lambda: psi_loop(q, qd, qr_d, qr_dd, arrays, psi, inner),  # noqa: B023
                outer,
            )
            / inner
        )
        t_step = (
            _per_call_us(
                lambda: step_loop(q, qd, qr_d, qr_dd, P_hat, r, arrays, psi, y, grad, inner),  # noqa: B023
                outer,
            )
            / inner
        )
        t_pin3 = _per_call_us(three_regs, k)
        t_psi_py = _per_call_us(lambda: robot.regressor(q, qd, qr_d, qr_dd), k)  # noqa: B023
        t_D = _per_call_us(lambda: mass_loop(q, arrays, D, inner), outer) / inner  # noqa: B023
        t_crba = _per_call_us(lambda: pin.crba(m, d, cfg), k)  # noqa: B023
        t_fd = (
            _per_call_us(
                lambda: fd_loop(q, qd, u, fric_P, fric_cols, arrays, out, inner),  # noqa: B023
                outer,
            )
            / inner
        )
        t_aba = _per_call_us(lambda: pin.aba(m, d, cfg, qd, u), k)  # noqa: B023
        t_fd_py = _per_call_us(
            lambda: FD(q, qd, u, False, fric_P, fric_cols, 0.05, arrays, out),  # noqa: B023
            k,
        )
        print(
            f"{name:<16} {n:>2} {p:>4} {build_ms:>9.1f} {pack_ms:>8.2f} {t_psi:>6.1f} "
            f"{t_step:>6.1f} {t_pin3:>9.1f} {t_step / t_pin3:>5.2f} {t_psi_py:>6.1f} "
            f"{t_D:>5.1f} {t_crba:>5.1f} {t_fd:>5.1f} {t_aba:>5.1f} {t_fd_py:>5.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
