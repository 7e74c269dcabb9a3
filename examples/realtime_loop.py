"""Drive a MuJoCo model of the paper's two-link arm with adaptarm's real-time controller at 1 kHz.

The loop is what runs on a real robot: read (q, qd), call ``ctrl.step(t, q, qd)``, send tau,
wait one period. Here "the robot" is MuJoCo, built inline from the physical realisation of the
paper's arm (``TwoLinkPlanar.paper().physical``: reduced gravity, so that P is Table 1 exactly),
with its actuator gains ``gear = a_i`` (the unknown input scaling A of Eq. 4). The torque is
held over each period while MuJoCo takes ``substeps`` RK4 steps (zero-order hold).

Half-way through, actuator 1 loses half its gain (a_1: 0.6 -> 0.3); the controller's drift
monitor (``ctrl.ratio_estimate()``, Eq. 24) follows a_2 / a_1 without knowing A or P.

Run::

    PYTHONPATH=src python examples/realtime_loop.py --duration 60
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from adaptarm.models import TwoLinkPlanar
from adaptarm.plants.mujoco import build_mjcf, tree_from_two_link
from adaptarm.realtime import Controller
from adaptarm.trajectories import Sines

#: the paper's initial estimate, Eq. (28)
P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]


def two_link_mjcf(physical: dict, gear, timestep: float) -> str:
    """MJCF of the paper's planar arm from adaptarm's MuJoCo plant builder (gear = a_i), with
    MuJoCo's RK4 integrator for ``mj_step``."""
    bodies, gravity = tree_from_two_link(physical)
    zero = np.zeros(len(bodies))
    return build_mjcf(bodies, gravity, gear=gear, damping=zero, frictionloss=zero, armature=zero,
                      name="two-link-paper", timestep=timestep, integrator="RK4")


def exciting_trajectory() -> Sines:
    """A persistently exciting sum of sines (rad, Hz) around a mid-range pose."""
    return Sines([0.3, 0.8], [[0.8, 0.4], [0.7, 0.4]], [[0.25, 0.6], [0.35, 0.8]])


def run(
    duration: float = 60.0, rate_hz: float = 1000.0, substeps: int = 4, *,
    input_scaling=(0.6, 0.6), step_at: float | None = None, step_to=(0.3, 0.6),
    trajectory=None, K=20.0, Ki=5.0, Gamma=5.0, torque_limit=None, output_every: int = 10,
) -> dict:
    """Run the loop; returns the logged signals (every ``output_every``-th step).

    ``step_at`` (s): when the actuator gains change to ``step_to`` (default: half-way). The arm
    starts on the trajectory (q = q_d(0), qd = q_d'(0)).
    """
    arm = TwoLinkPlanar.paper()
    h = 1.0 / rate_hz
    model = mujoco.MjModel.from_xml_string(two_link_mjcf(arm.physical, input_scaling, h / substeps))
    data = mujoco.MjData(model)
    traj = exciting_trajectory() if trajectory is None else trajectory
    ctrl = Controller(
        arm, traj, A_hat=1.0, K=K, Ki=Ki, Gamma=Gamma, P_hat0=P_HAT0, torque_limit=torque_limit,
    )
    data.qpos[:] = traj(0.0).q_d
    data.qvel[:] = traj(0.0).qd_d
    mujoco.mj_forward(model, data)
    step_at = duration / 2 if step_at is None else step_at
    n_steps = int(round(duration * rate_hz))
    log = {key: [] for key in ("t", "q", "q_d", "tau", "P_hat", "ratio", "a")}
    changed = False
    for k in range(n_steps + 1):
        t = k * h
        if not changed and t >= step_at:
            model.actuator_gear[:, 0] = step_to  # the drives age: A changes, nobody is told
            changed = True
        tau = ctrl.step(t, data.qpos, data.qvel)
        if k % output_every == 0:
            log["t"].append(t)
            log["q"].append(data.qpos.copy())
            log["q_d"].append(traj(t).q_d)
            log["tau"].append(tau.copy())
            log["P_hat"].append(ctrl.P_hat)
            log["ratio"].append(ctrl.ratio_estimate())
            log["a"].append(model.actuator_gear[:, 0].copy())
        if k == n_steps:
            break
        data.ctrl[:] = tau
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    return {key: np.array(v) for key, v in log.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated time, s")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz")
    args = ap.parse_args(argv)
    out = run(args.duration, args.rate)
    t, e = out["t"], out["q_d"] - out["q"]
    half = t >= t[-1] / 2
    print(f"{'window':<22}{'rms e1 [rad]':>14}{'rms e2 [rad]':>14}{'a2/a1 est':>11}{'a2/a1 true':>11}")
    for name, mask in (("before the gain step", ~half), ("after the gain step", half)):
        rms = np.sqrt(np.mean(e[mask] ** 2, axis=0))
        i = np.flatnonzero(mask)[-1]
        true = out["a"][i, 1] / out["a"][i, 0]
        print(f"{name:<22}{rms[0]:>14.2e}{rms[1]:>14.2e}{out['ratio'][i, 1]:>11.3f}{true:>11.3f}")
    print("final P_hat:", np.array2string(out["P_hat"][-1], precision=3))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
