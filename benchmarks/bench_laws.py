"""Cost of each law in the compiled sampled loop (paper's arm, 1 kHz, one RK4 step per sample).

Runs 8 s of the four-move waypoint sequence of examples/laws.toml (8000 samples) per law after
a warm-up run and prints the best of five wall times, in ms per run and us per sample.

Run::

    PYTHONPATH=src python benchmarks/bench_laws.py
"""

from __future__ import annotations

import time

import numpy as np

from adaptarm.control import AdaptiveController
from adaptarm.control.laws import (
    CompositeController,
    ConcurrentLearningController,
    PDGravityController,
    SlotineLiController,
)
from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.simulation.compiled.engine import simulate_compiled
from adaptarm.trajectories import Waypoints


def main() -> None:
    m = TwoLinkPlanar.paper()
    P0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])
    traj = Waypoints([0, 0], [[1, 2], [-0.5, 1], [0.5, -1], [0, 0]], [1.0] * 4)
    plant = AnalyticPlant(m, [0.6, 0.8])
    laws = [
        AdaptiveController(m, K=[20, 10], Gamma=2.0, P_hat0=P0),
        PDGravityController(m, Kp=[30, 20], Kv=[15, 8]),
        SlotineLiController(m, K=[20, 10], Gamma=0.5, P_hat0=P0),
        CompositeController(m, K=[20, 10], Gamma=30.0, P_hat0=P0, kappa=30.0),
        ConcurrentLearningController(m, K=[20, 10], Gamma=2.0, P_hat0=P0, kappa=20.0,
                                     stack_size=10),
    ]
    kw = dict(duration=8.0, rate_hz=1000.0, output_dt=0.01, substeps=1, true_model=m)
    print(f"{'law':22s} {'ms / run':>9s} {'us / sample':>12s}")
    for c in laws:
        simulate_compiled(plant, c, traj, **kw)
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            simulate_compiled(plant, c, traj, **kw)
            best = min(best, time.perf_counter() - t0)
        print(f"{c.law:22s} {best * 1e3:9.1f} {best / 8000 * 1e6:12.2f}")


if __name__ == "__main__":
    main()
