"""Cost of each law in the compiled sampled loop (paper's arm, 1 kHz, one RK4 step per sample).

Runs 8 s of the four-move waypoint sequence of examples/laws.toml (8000 samples) per law after
a warm-up run and prints the best of five wall times, in ms per run and us per sample.

With ``--panda``: 5 s of the standard suite's Panda run (1 kHz, 5000 samples, its gains) for
the paper's law and each prediction-error law through ``adaptarm.simulate`` (compiled loop; a
warm-up run first, then the best of three).

With ``--python-step``: the cost of one ``Controller.evaluate`` (what the continuous engine and
the Python sampled loop call at every evaluation: the signals, the model's regressor and the
law's compiled function) per law on the paper's arm, the median of seven rounds of 2000 calls.

Run::

    PYTHONPATH=src python benchmarks/bench_laws.py
    PYTHONPATH=src python benchmarks/bench_laws.py --panda
    PYTHONPATH=src python benchmarks/bench_laws.py --python-step
"""

from __future__ import annotations

import argparse
import copy
import time
import warnings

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
        ConcurrentLearningController(
            m, K=[20, 10], Gamma=2.0, P_hat0=P0, kappa=20.0, stack_size=10
        ),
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


#: the standard suite's Panda robot (src/adaptarm/suites/standard.toml), 5 s at 1 kHz
_Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
PANDA = {
    "robot": {"model": "panda"},
    "plant": {"input_scaling": [0.6] * 7, "initial_q": _Q0},
    "controller": {
        "K": [40.0, 40.0, 20.0, 20.0, 5.0, 5.0, 2.0],
        "Ki": 0.0,
        "gamma": 1.0,
        "initial_parameter_scale": 0.5,
        "filter": {"lambda": 10.0},
    },
    "trajectory": {
        "kind": "waypoints",
        "q0": _Q0,
        "points": [[0.5, -0.4, -0.4, -1.9, 0.5, 1.2, 1.4], [-0.3, -0.6, 0.3, -2.2, -0.3, 1.8, 0.4]],
        "durations": [1.0, 1.0],
        "dwell": 0.5,
    },
    "simulation": {
        "mode": "sampled",
        "engine": "compiled",
        "duration": 5.0,
        "rate_hz": 1000.0,
        "output_dt": 0.005,
    },
}


def panda() -> None:
    import adaptarm

    laws = [
        ("adaptive", {"law": "adaptive"}),
        ("composite (gradient)", {"law": "composite", "least_squares": False}),
        ("composite (LS)", {"law": "composite", "least_squares": True}),
    ]
    laws.append(("concurrent-learning", {"law": "concurrent-learning"}))
    print(f"{'Panda, 5 s at 1 kHz':22s} {'s / run':>9s} {'us / sample':>12s}")
    for name, keys in laws:
        scn = copy.deepcopy(PANDA)
        scn["controller"].update(keys)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            adaptarm.simulate(scn)
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                adaptarm.simulate(scn)
                best = min(best, time.perf_counter() - t0)
        print(f"{name:22s} {best:9.2f} {best / 5000 * 1e6:12.1f}")


def python_step() -> None:
    """us per Controller.evaluate of each law on the paper's arm."""
    import statistics

    from adaptarm.control import ComputedTorqueController
    from adaptarm.signals import Reference

    m = TwoLinkPlanar.paper()
    P0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])
    laws = {
        "adaptive": AdaptiveController(m, K=20.0, Ki=40.0, Gamma=0.5, P_hat0=P0),
        "computed-torque": ComputedTorqueController(m, Kp=100.0, Kv=20.0),
        "pd-gravity": PDGravityController(m, Kp=100.0, Kv=20.0),
        "slotine-li": SlotineLiController(m, K=20.0, Gamma=0.5),
        "composite": CompositeController(m, K=20.0, Ki=40.0, Gamma=0.5, P_hat0=P0),
    }
    ref = Reference(np.array([0.4, 0.8]), np.array([0.3, 0.6]), np.array([0.1, -0.2]))
    q, qd = np.array([0.35, 0.7]), np.array([0.2, 0.5])
    print(f"{'law':22s} {'us/evaluate':>12s}")
    for name, law in laws.items():
        x = law.initial_state()
        law.evaluate(0.0, q, qd, ref, x)  # compiles (or loads) the law's entries
        rounds = []
        for _ in range(7):
            t0 = time.perf_counter()
            for _ in range(2000):
                law.evaluate(0.0, q, qd, ref, x)
            rounds.append((time.perf_counter() - t0) / 2000 * 1e6)
        print(f"{name:22s} {statistics.median(rounds):12.1f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--panda", action="store_true", help="the Panda's prediction-error laws")
    ap.add_argument(
        "--python-step", action="store_true", help="us per Controller.evaluate of each law"
    )
    a = ap.parse_args()
    if a.python_step:
        python_step()
    elif a.panda:
        panda()
    else:
        main()
