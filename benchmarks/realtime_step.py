"""Cost of one real-time control step and of one sampled-data engine sample (paper's arm).

Prints a table of microseconds per call (median over batches), for:

- ``Controller.step`` (guard + Euler update + law + clip), plain and with a projection box;
- the law alone (``AdaptiveController.evaluate``) and the reference (``trajectory(t)``);
- one sample of ``simulate_sampled`` (controller + 4 RK4 plant substeps), for comparison.

Run::

    PYTHONPATH=src python benchmarks/realtime_step.py [--calls 20000]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from adaptarm.control.robust import BoxProjection
from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.realtime import Controller
from adaptarm.simulation.sampled import simulate_sampled
from adaptarm.trajectories import Sines

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]


def _per_call(fn, calls: int, batches: int = 7) -> float:
    per = []
    m = calls // batches
    for b in range(batches):
        t0 = time.perf_counter()
        for k in range(b * m, (b + 1) * m):
            fn(k)
        per.append((time.perf_counter() - t0) / m)
    return statistics.median(per) * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args(argv)
    arm = TwoLinkPlanar.paper()
    traj = Sines([0.3, 0.8], [[0.8, 0.4], [0.7, 0.4]], [[0.25, 0.6], [0.35, 0.8]])
    rng = np.random.default_rng(0)
    Q = rng.normal(0, 0.1, (1024, 2)) + [0.3, 0.8]
    QD = rng.normal(0, 0.5, (1024, 2))
    h = 1e-3

    plain = Controller(
        arm, traj, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0, torque_limit=[60.0, 60.0]
    )
    box = BoxProjection([0.1] * 8, [10.0] * 8)
    proj = Controller(arm, traj, K=20.0, Ki=5.0, Gamma=5.0, P_hat0=P_HAT0, robust=box)
    law = plain.law
    x = law.initial_state()

    rows = [
        (
            "Controller.step (torque limit)",
            _per_call(lambda k: plain.step(k * h, Q[k & 1023], QD[k & 1023]), args.calls),
        ),
        (
            "Controller.step (projection box)",
            _per_call(lambda k: proj.step(k * h, Q[k & 1023], QD[k & 1023]), args.calls),
        ),
        (
            "AdaptiveController.evaluate",
            _per_call(
                lambda k: law.evaluate(k * h, Q[k & 1023], QD[k & 1023], traj(k * h), x), args.calls
            ),
        ),
        ("Sines trajectory(t)", _per_call(lambda k: traj(k * h), args.calls)),
    ]
    plant = AnalyticPlant(arm, [0.6, 0.6])
    n = 2000
    t0 = time.perf_counter()
    simulate_sampled(plant, law, traj, duration=n * h, rate_hz=1000.0, substeps=4, output_dt=0.1)
    rows.append(("simulate_sampled, one sample (4 RK4)", (time.perf_counter() - t0) / n * 1e6))

    print(f"{'operation (two-link arm, Python)':<40}{'us per call':>12}")
    for name, us in rows:
        print(f"{name:<40}{us:>12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
