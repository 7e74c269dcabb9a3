"""adaptarm benchmarks: one command, one table.

    PYTHONPATH=src python benchmarks/run.py            # full table (about 3 minutes on 2 cores)
    PYTHONPATH=src python benchmarks/run.py --quick    # smaller sweep, fewer repeats
    PYTHONPATH=src python benchmarks/run.py --c-only   # only the table against the C loop
    PYTHONPATH=src python benchmarks/run.py --compile  # each kernel set's first run, cold

Every figure is a median over repeats and stands next to a baseline measured in the same run, so
that ratios hold on a noisy machine. The baseline is a plain SciPy closed loop of the same
scenario written below (``scipy_baseline``): the controller of Eqs. (17), (18), (23) in NumPy at
1 kHz with zero-order hold and forward Euler, and the plant of Eq. (4) integrated over each
sample by :func:`scipy.integrate.solve_ivp` (RK45, rtol 1e-8, atol 1e-10).

A second table sets adaptarm against ``benchmarks/c/paper_loop.c``, a plain C implementation of
the same sampled paper loop (built here with the system's ``cc -O2``; it times its own loop with
``clock_gettime`` and prints the median and its final state, which must agree with
``adaptarm.simulate`` of the same scenario to 1e-12). The target rows are paired: the same C
file, built also as a shared library, is loaded into this process, and each round runs the C
loop seven times, then adaptarm seven times (the least of each kept); the row gives the median
of the rounds' ratios, so that a change in the machine's load between the two does not enter a
ratio.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.integrate

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import adaptarm  # noqa: E402
from adaptarm.scenario import build, load_scenario, read_toml  # noqa: E402

PAPER_TOML = ROOT / "examples" / "paper.toml"
SWEEP_TOML = ROOT / "examples" / "sweeps" / "paper.toml"
OWN_LAW = ROOT / "examples" / "laws" / "normalized.py"


def paper(substeps: int = 1, duration: float = 5.0) -> dict:
    scn = read_toml(PAPER_TOML)
    scn["simulation"].update(
        mode="sampled", rate_hz=1000.0, substeps=substeps, duration=duration, engine="compiled"
    )
    for key in ("method", "rtol", "atol", "max_evaluations"):  # continuous-only keys
        scn["simulation"].pop(key, None)
    return scn


def median_time(fn, repeats: int, number: int = 1) -> float:
    """Median over ``repeats`` of the mean time of ``number`` calls, s."""
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t0) / number)
    return statistics.median(out)


# ------------------------------------------------------------------------- the SciPy baseline
def scipy_baseline(scn: dict):
    """Plain SciPy sampled-data closed loop of ``scn`` (first-order H(s), diagonal gains)."""
    s = load_scenario(scn)
    o = build(s)
    model, ctrl, traj = o.model, o.controller, o.trajectory
    A = np.asarray(s["plant"]["input_scaling"], float)
    lam = ctrl.filter.c
    A_hat_inv, K, Ki, Gamma = ctrl.A_hat_inv, ctrl.K, ctrl.Ki, ctrl.Gamma
    sim = s["simulation"]
    h = 1.0 / sim["rate_hz"]
    N = int(round(sim["duration"] * sim["rate_hz"]))
    n = model.dof
    y = np.zeros(2 * n)
    z = np.zeros(n)
    P_hat = ctrl.P_hat0.copy()
    Q = np.empty((N + 1, n))

    def plant(t, yy, tau):
        q, qd = yy[:n], yy[n:]
        D = model.mass_matrix(q)
        b = model.coriolis_matrix(q, qd) @ qd + model.gravity(q)
        return np.concatenate((qd, np.linalg.solve(D, A * tau - b)))

    for k in range(N + 1):
        t = k * h
        q_d, qd_d, qdd_d = traj(t)
        q, qd = y[:n], y[n:]
        e, ed = q_d - q, qd_d - qd
        r = ed + lam * e
        Psi = model.regressor(q, qd, qd_d + lam * e, qdd_d + lam * ed)
        tau = A_hat_inv * (Psi @ P_hat + K @ r + Ki @ z)
        Q[k] = q
        if k == N:
            break
        z = z + h * r
        P_hat = P_hat + h * (Gamma @ (Psi.T @ r))
        sol = scipy.integrate.solve_ivp(plant, (t, t + h), y, args=(tau,), rtol=1e-8, atol=1e-10)
        y = sol.y[:, -1]
    return Q


# ------------------------------------------------------------------------------------- rows
def row(name, value, unit, baseline=None, target=""):
    ratio = "" if baseline is None or value is None else f"{baseline / value:,.0f}x"
    fmt = lambda v: "n/a" if v is None else f"{v:,.3g} {unit}"  # noqa: E731
    return (name, fmt(value), "" if baseline is None else fmt(baseline), ratio, target)


def bench_paper(repeats: int, base_repeats: int):
    rows = []
    base = median_time(lambda: scipy_baseline(paper(1)), base_repeats)
    for sub in (1, 4):
        scn = load_scenario(paper(sub))
        t = median_time(lambda: adaptarm.simulate(scn), repeats)  # noqa: B023
        target = ">= 20x and < 5 ms" if sub == 1 else ""
        rows.append(
            row(
                f"paper 5 s @ 1 kHz, RK4 x{sub}/sample: compiled", t * 1e3, "ms", base * 1e3, target
            )
        )
    rows.append(
        row(
            "paper 5 s @ 1 kHz, RK4 x1: compiled loop kernel only",
            kernel_time(repeats) * 1e3,
            "ms",
            base * 1e3,
            "(no packing, no Result)",
        )
    )
    py = load_scenario(dict(paper(1), simulation=dict(paper(1)["simulation"], engine="python")))
    tp = median_time(lambda: adaptarm.simulate(py), base_repeats)
    rows.append(row("paper 5 s @ 1 kHz, RK4 x1: adaptarm Python path", tp * 1e3, "ms", base * 1e3))
    # agreement: compiled vs the SciPy baseline (same scenario, RK45 plant) and vs adaptarm's
    # Python sampled loop (same semantics), for RK4 x1 and x4
    rc = adaptarm.simulate(load_scenario(paper(1)))
    agree = {"baseline q": float(np.abs(rc.q - scipy_baseline(paper(1))).max())}
    for sub in (1, 4):
        a = adaptarm.simulate(load_scenario(paper(sub)))
        b = adaptarm.simulate(
            load_scenario(
                dict(paper(sub), simulation=dict(paper(sub)["simulation"], engine="python"))
            )
        )
        for key in ("q", "qd", "tau", "P_hat", "V"):
            agree[f"python x{sub} {key}"] = float(np.abs(getattr(a, key) - getattr(b, key)).max())
    return rows, base, agree


def kernel_time(repeats: int) -> float:
    """The compiled loop alone (arrays packed once, output buffers reused)."""
    from adaptarm.simulation.compiled.engine import pack_run, run_arrays
    from adaptarm.simulation.summary import row_size

    o = build(load_scenario(paper(1)))
    ra = pack_run(
        o.plant,
        o.controller,
        o.trajectory,
        duration=5.0,
        rate_hz=1000.0,
        output_dt=1e-3,
        substeps=1,
    )
    n, N = 2, ra.n_out
    out = dict(
        T=np.empty(N),
        Y=np.empty((N, 2 * n + o.controller.n_states)),
        TAU=np.empty((N, n)),
        E=np.empty((N, n)),
        R=np.empty((N, n)),
        V=np.empty(N),
        QM=np.empty((0, 0)),
        REF=np.empty((3, N, n)),
        metrics=np.empty(row_size(n)),
    )

    def run():
        run_arrays(ra, ra.x0.copy(), **out)

    return median_time(run, repeats)


def bench_step(repeats: int, base_per_step: float):
    import numba

    from adaptarm.simulation.compiled.engine import loop_module, pack_run

    scn = load_scenario(paper(1))
    o = build(scn)
    ra = pack_run(
        o.plant,
        o.controller,
        o.trajectory,
        duration=5.0,
        rate_hz=1000.0,
        output_dt=1e-3,
        substeps=1,
    )
    loop = loop_module("adaptarm.models.kernels_two_link")
    step = loop.controller_step

    n, p = 2, 8
    x0 = ra.x0.copy()
    q = np.array([0.1, 0.2])
    rest = (
        np.array([0.3, 0.4]),
        np.array([0.5, 0.6]),
        np.array([0.1, 0.1]),
        np.array([0.2, 0.2]),
        x0[:n].copy(),
        x0[n : n + p].copy(),
        x0[n + p :].copy(),
        ra.geom,
        ra.law,
        *np.empty((6, n)),
        np.empty((n, p)),
        np.empty(n),
        np.empty(n),
        np.empty(p),
        np.empty(0),
    )
    args = [q, *rest]
    # the step's argument list written out (a jitted closure cannot take *args)
    names = [f"a{i}" for i in range(len(args))]
    src = (
        f"def many(N, {', '.join(names)}):\n    acc = 0.0\n    for k in range(N):\n"
        f"        a0[0] = 1e-7 * k\n        step({', '.join(names)})\n"
        f"        acc += {names[-4]}[0] + {names[-2]}[3]\n    return acc\n"
    )
    scope = {"step": step}
    exec(src, scope)  # noqa: S102
    many = numba.njit(scope["many"])
    N = 200_000
    t = median_time(lambda: many(N, *args), repeats) / N
    tp = median_time(lambda: step(*args), repeats, number=2000)
    py = median_time(
        lambda: o.controller.evaluate(0.1, args[0], args[1], o.trajectory(0.1), ra.x0), repeats, 200
    )
    return [
        row(
            "one controller step in the compiled loop (2-link)",
            t * 1e9,
            "ns",
            base_per_step * 1e9,
            "< 100 ns",
        ),
        row(
            "one compiled step called from Python (2-link)",
            tp * 1e6,
            "us",
            base_per_step * 1e6,
            "< 5 us (real-time API)",
        ),
        row(
            "one AdaptiveController.evaluate (Python, 2-link)", py * 1e6, "us", base_per_step * 1e6
        ),
    ]


def bench_sweep(runs: int, workers: int, base_run: float):
    from adaptarm.backends import LocalBackend
    from adaptarm.sweep import load_sweep, run_sweep

    raw = read_toml(SWEEP_TOML)
    raw["runs"] = runs
    raw["base"] = str(PAPER_TOML)
    spec = load_sweep(raw)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(
            spec, Path(tmp) / "out", backend=LocalBackend(workers), progress=False, plots=False
        )
        t = time.perf_counter() - t0
    peak_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    peak_child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    est = base_run * runs / workers
    return [
        row(
            f"sweep: {runs} paper runs, {workers} processes, table written",
            t,
            "s",
            est,
            "< 60 s for 10,000" + (" (extrapolated baseline)"),
        ),
        (
            "sweep: peak resident memory (parent / largest worker)",
            f"{peak_self:,.0f} / {peak_child:,.0f} MB",
            "",
            "",
            "< 2 GB",
        ),
        ("sweep: failed runs", f"{res.failed} of {runs}", "", "", ""),
    ]


def bench_panda(repeats: int):
    """examples/panda.toml (Pinocchio plant) sampled at 1 kHz for 10 s, one RK4 step a sample."""
    from adaptarm.models import available_models

    if "panda" not in available_models():
        return [("panda 10 s @ 1 kHz (7 joints)", "n/a (model not available)", "", "", "< 3 s")]
    raw = read_toml(ROOT / "examples" / "panda.toml")
    raw.setdefault("simulation", {}).update(
        mode="sampled", duration=10.0, rate_hz=1000.0, substeps=1, output_dt=1e-3
    )
    for key in ("method", "rtol", "atol", "max_evaluations"):  # continuous-only keys
        raw["simulation"].pop(key, None)
    s = load_scenario(raw)
    t = median_time(lambda: adaptarm.simulate(s), repeats)
    res = adaptarm.simulate(s)
    return [
        (
            f"panda 10 s @ 1 kHz (7 joints), {res.solver.get('engine', 'Python/Pinocchio')} path",
            f"{t:,.3g} s",
            "",
            "",
            "< 3 s",
        )
    ]


# ------------------------------------------------------------------- the plain C reference loop
C_SOURCE = ROOT / "benchmarks" / "c" / "paper_loop.c"
REAL_ROBOT_TOML = ROOT / "examples" / "real_robot.toml"


def build_c_loop(folder: Path) -> tuple[Path | None, str]:
    """Compile ``benchmarks/c/paper_loop.c`` with the system C compiler (``cc -O2``) into
    ``folder``; (path, "") or (None, why not)."""
    cc = shutil.which("cc")
    if cc is None:
        return None, "no C compiler (cc) on PATH"
    exe = folder / "paper_loop"
    for argv in (
        [cc, "-O2", "-o", str(exe), str(C_SOURCE), "-lm"],
        [cc, "-O2", "-shared", "-fPIC", "-o", str(exe.with_suffix(".so")), str(C_SOURCE), "-lm"],
    ):
        proc = subprocess.run(argv, capture_output=True, text=True)
        if proc.returncode != 0:
            return None, f"cc failed: {proc.stderr.strip().splitlines()[-1:]}"
    return exe, ""


def c_loop_in_process(exe: Path):
    """``f(substeps) -> s``: one run of the C loop in this process (the shared library that
    :func:`build_c_loop` builds beside ``exe``), timed by the C code itself."""
    import ctypes

    lib = ctypes.CDLL(str(exe.with_suffix(".so")))
    f = lib.paper_loop_time
    f.argtypes = [ctypes.c_int]
    f.restype = ctypes.c_double

    def once(substeps: int) -> float:
        t = f(substeps)
        if t < 0:
            raise RuntimeError("the C loop failed")
        return t

    return once


def run_c_loop(exe: Path, substeps: int, repeats: int, grid: Path | None = None) -> dict:
    """One invocation of the C loop: its median loop time (s), final state and metrics, and
    with ``grid`` its output grid (t, q, qd, tau, P_hat per row) as an array."""
    argv = [str(exe), str(substeps), str(repeats)] + ([str(grid)] if grid else [])
    out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
    vals = {}
    for line in out.splitlines():
        key, *rest = line.split()
        vals[key] = np.array([float(v) for v in rest])
    res = {
        "time": float(vals["time_s"][0]),
        "time_min": float(vals["time_min_s"][0]),
        **{k: vals[k] for k in ("q", "qd", "z", "P_hat", "tau", "metrics")},
    }
    if grid is not None:
        res["grid"] = np.fromfile(grid).reshape(-1, 15)
    return res


def real_robot(duration: float = 5.0) -> dict:
    """examples/real_robot.toml (every fault, sigma-modification) cut to ``duration``, with its
    step of A moved to the middle of the run so that every fault acts."""
    raw = read_toml(REAL_ROBOT_TOML)
    raw["simulation"]["duration"] = duration
    raw["plant"]["input_scaling_change"]["at"] = duration / 2
    return raw


def bench_c(repeats: int) -> tuple[list, list[str], bool]:
    """Rows of adaptarm against the C loop, measured in this run; (rows, notes, agreed)."""
    with tempfile.TemporaryDirectory() as tmp:
        exe, why = build_c_loop(Path(tmp))
        if exe is None:
            return [("C reference loop, paper 5 s @ 1 kHz", f"n/a ({why})", "", "", "")], [], True
        return _bench_c(exe, Path(tmp), repeats)


def paired(exe: Path, substeps: int, fn, rounds: int, per_round: int = 7):
    """The C loop and ``fn`` back to back in this process: in each of ``rounds`` rounds,
    ``per_round`` runs of the C loop (:func:`c_loop_in_process`), then ``per_round`` calls of
    ``fn``, so that both see the same load of a shared machine within some 30 ms, each in its
    own steady state (a call right after the other's would find its caches taken); the least
    of each in a round drops its short spikes. Returns (median of fn's times, median of the
    C times, median of the rounds' ratios), s."""
    c_once = c_loop_in_process(exe)
    fn()
    c_once(substeps)
    ts, cs, ratios = [], [], []
    for _ in range(rounds):
        tc = min(c_once(substeps) for _ in range(per_round))
        t = min_time(fn, per_round)
        ts.append(t)
        cs.append(tc)
        ratios.append(t / tc)
    return statistics.median(ts), statistics.median(cs), statistics.median(ratios)


def distinct_paired(exe: Path, rounds: int, per_round: int = 7):
    """As :func:`paired`, with a new scenario for each call of ``adaptarm.simulate`` (the
    paper's, its gain K differing by 1e-4 from every other call's, given as a dict: what an
    optimiser or a user's own loop does), and the median of a round's calls, not their least.
    Returns (median of the rounds' medians, median of the C times, median of the ratios)."""
    import copy

    c_once = c_loop_in_process(exe)
    base = paper(1)
    scenarios = []
    for k in range(rounds * per_round + 1):
        scn = copy.deepcopy(base)
        scn["controller"]["K"] = [20.0 + 1e-4 * k, 20.0]
        scenarios.append(scn)
    adaptarm.simulate(scenarios.pop())
    c_once(1)
    ts, cs, ratios = [], [], []
    for _ in range(rounds):
        tc = min(c_once(1) for _ in range(per_round))
        times = []
        for _ in range(per_round):
            scn = scenarios.pop()
            t0 = time.perf_counter()
            adaptarm.simulate(scn)
            times.append(time.perf_counter() - t0)
        t = statistics.median(times)
        ts.append(t)
        cs.append(tc)
        ratios.append(t / tc)
    return statistics.median(ts), statistics.median(cs), statistics.median(ratios)


def python_per_call(calls: int = 1500) -> float:
    """The median over ``calls`` distinct paper scenarios (as :func:`distinct_paired` makes
    them) of a call's time less its compiled loop's (``run_arrays``, timed around it): the
    Python of ``adaptarm.simulate`` outside the kernel, s."""
    import copy

    from adaptarm.simulation.compiled import engine

    base = paper(1)
    scenarios = []
    for k in range(calls + 20):
        scn = copy.deepcopy(base)
        scn["controller"]["K"] = [20.0 + 1e-4 * k + 0.5, 20.0]  # (none of distinct_paired's)
        scenarios.append(scn)
    inside = [0.0]
    run_arrays = engine.run_arrays

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return run_arrays(*args, **kwargs)
        finally:
            inside[0] += time.perf_counter() - t0

    outside = []
    engine.run_arrays = timed
    try:
        for i, scn in enumerate(scenarios):
            inside[0] = 0.0
            t0 = time.perf_counter()
            adaptarm.simulate(scn)
            if i >= 20:  # (the first calls warm the caches)
                outside.append(time.perf_counter() - t0 - inside[0])
    finally:
        engine.run_arrays = run_arrays
    return statistics.median(outside)


def _bench_c(exe: Path, tmp: Path, repeats: int) -> tuple[list, list[str], bool]:
    c = {sub: run_c_loop(exe, sub, max(21, 2 * repeats), tmp / f"grid{sub}.bin") for sub in (1, 4)}
    rows, notes, agreed = [], [], True
    fmt = lambda v: f"{v * 1e3:,.3g} ms"  # noqa: E731
    for sub in (1, 4):
        rows.append(
            (
                f"C reference loop, paper 5 s @ 1 kHz, RK4 x{sub}",
                fmt(c[sub]["time"]),
                fmt(c[sub]["time"]),
                "1.0x",
                "",
            )
        )
    for sub in (1, 4):
        scn = load_scenario(paper(sub))
        res = adaptarm.simulate(scn)
        engine = res.solver.get("engine", "python")
        if sub == 1:
            t, tc, ratio = paired(exe, sub, lambda: adaptarm.simulate(scn), repeats)  # noqa: B023
            rows.append(
                (
                    f"adaptarm.simulate paper 5 s @ 1 kHz, RK4 x1 ({engine}), paired "
                    f"with the C loop in one process: {repeats} rounds of min of 7",
                    fmt(t),
                    fmt(tc),
                    f"{ratio:.2f}x",
                    "<= 1.3x",
                )
            )
            t, tc, ratio = distinct_paired(exe, repeats)
            rows.append(
                (
                    "adaptarm.simulate of a new paper scenario each call (a dict, K differing "
                    f"by 1e-4), paired with the C loop: {repeats} rounds, median of 7 calls "
                    "against the least of 7 C runs",
                    fmt(t),
                    fmt(tc),
                    f"{ratio:.2f}x",
                    "<= 1.5x",
                )
            )
            t_py = python_per_call()
            rows.append(
                (
                    "Python of adaptarm.simulate outside the compiled loop, a new paper "
                    "scenario each call: median of 1,500 calls, each less its loop's time",
                    fmt(t_py),
                    fmt(tc),
                    f"{t_py / tc:.2f}x",
                    "<= 0.3 ms",
                )
            )
        else:
            t = median_time(lambda: adaptarm.simulate(scn), repeats)  # noqa: B023
            rows.append(
                (
                    f"adaptarm.simulate paper 5 s @ 1 kHz, RK4 x4 ({engine})",
                    fmt(t),
                    fmt(c[sub]["time"]),
                    f"{t / c[sub]['time']:.2f}x",
                    "",
                )
            )
        g = c[sub]["grid"]
        diff = {
            "q": np.abs(g[:, 1:3] - res.q).max(),
            "qd": np.abs(g[:, 3:5] - res.qd).max(),
            "tau": np.abs(g[:, 5:7] - res.tau).max(),
            "P_hat": np.abs(g[:, 7:15] - res.P_hat).max(),
        }
        final = max(
            np.abs(c[sub]["q"] - res.q[-1]).max(), np.abs(c[sub]["P_hat"] - res.P_hat[-1]).max()
        )
        ok = final <= 1e-12 and diff["q"] <= 1e-12 and diff["P_hat"] <= 1e-12
        agreed &= ok
        notes.append(
            f"C loop vs adaptarm.simulate, RK4 x{sub}: final q/P_hat {final:.1e}, over "
            f"the grid "
            + ", ".join(f"{k} {v:.1e}" for k, v in diff.items())
            + ("" if ok else "  MISMATCH (> 1e-12)")
        )
    # minimum of N against the C loop's minimum (the figures least disturbed by other load)
    cmin = c[1]["time_min"]
    rows.append(("C reference loop, paper RK4 x1, min", fmt(cmin), fmt(cmin), "1.0x", ""))
    tk = min_time(_kernel_run(), 3 * repeats)
    rows.append(
        (
            f"compiled kernel alone (run_arrays), paper RK4 x1, min of {3 * repeats}",
            fmt(tk),
            fmt(cmin),
            f"{tk / cmin:.2f}x",
            "~1-1.3x",
        )
    )
    scn = load_scenario(paper(1))
    t = min_time(lambda: adaptarm.simulate(scn), 3 * repeats)
    rows.append(
        (
            f"adaptarm.simulate paper RK4 x1, min of {3 * repeats}",
            fmt(t),
            fmt(cmin),
            f"{t / cmin:.2f}x",
            "<= 1.5x",
        )
    )
    scn = load_scenario(real_robot(5.0))
    engine = adaptarm.simulate(scn).solver.get("engine", "python")
    t, tc, ratio = paired(exe, 1, lambda: adaptarm.simulate(scn), repeats)
    rows.append(
        (
            f"adaptarm.simulate examples/real_robot.toml 5 s, every fault + sigma ({engine}),"
            f" paired with the C loop's plain run in one process: {repeats} rounds of min "
            f"of 7",
            fmt(t),
            fmt(tc),
            f"{ratio:.2f}x",
            "<= 2x",
        )
    )
    t = min_time(lambda: adaptarm.simulate(scn), 3 * repeats)
    rows.append(
        (
            f"adaptarm.simulate examples/real_robot.toml 5 s, min of {3 * repeats}",
            fmt(t),
            fmt(cmin),
            f"{t / cmin:.2f}x",
            "<= 2x",
        )
    )
    rows += _own_law_rows(exe, repeats, fmt)
    cold, warm = cold_compile()
    rows.append(
        (
            "cold compile: first adaptarm.simulate of the paper in a new process, empty cache",
            f"{cold:,.1f} s",
            "",
            "",
            "",
        )
    )
    rows.append(
        ("the same with the cache filled (a second process)", f"{warm * 1e3:,.3g} ms", "", "", "")
    )
    return rows, notes, agreed


def own_law(substeps: int = 1) -> dict:
    """The paper's run with the law of ``examples/laws/normalized.py`` (a user's law file, the
    Law interface) in place of the built-in adaptive law: the same gains, gamma = 0.5, nu = 0.3."""
    scn = paper(substeps)
    scn["controller"]["law"] = f"{OWN_LAW}:NormalizedGradient"
    scn["controller"]["nu"] = 0.3
    return scn


def _own_law_rows(exe: Path, repeats: int, fmt) -> list:
    """A user's law against the built-in adaptive law on the same scenario, each paired with
    the C loop in the same rounds: the cost of the Law interface (and of one normalisation)."""
    mine, built_in = load_scenario(own_law(1)), load_scenario(paper(1))
    engine = adaptarm.simulate(mine).solver.get("engine", "python")
    t_b, tc_b, r_b = paired(exe, 1, lambda: adaptarm.simulate(built_in), repeats)
    t_m, tc_m, r_m = paired(exe, 1, lambda: adaptarm.simulate(mine), repeats)
    return [
        (
            f"adaptarm.simulate paper 5 s, RK4 x1, built-in adaptive law, paired ({repeats} "
            "rounds)",
            fmt(t_b),
            fmt(tc_b),
            f"{r_b:.2f}x",
            "",
        ),
        (
            f"adaptarm.simulate paper 5 s, RK4 x1, examples/laws/normalized.py ({engine}), paired "
            f"({repeats} rounds)",
            fmt(t_m),
            fmt(tc_m),
            f"{r_m:.2f}x",
            f"<= 1.3 x built-in: {r_m / r_b:.2f}",
        ),
    ]


def min_time(fn, repeats: int) -> float:
    """Least time of one call over ``repeats`` (the machine is shared: the minimum is the
    figure least disturbed by other load), s."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _kernel_run():
    """The compiled loop alone on the paper run (arrays packed once, output buffers reused)."""
    from adaptarm.simulation.compiled.engine import pack_run, run_arrays
    from adaptarm.simulation.summary import row_size

    o = build(load_scenario(paper(1)))
    ra = pack_run(
        o.plant,
        o.controller,
        o.trajectory,
        duration=5.0,
        rate_hz=1000.0,
        output_dt=1e-3,
        substeps=1,
    )
    n, N = 2, ra.n_out
    out = (
        np.empty(N),
        np.empty((N, 2 * n + o.controller.n_states)),
        np.empty((N, n)),
        np.empty((N, n)),
        np.empty((N, n)),
        np.empty(N),
        np.empty((0, 0)),
        np.empty((3, N, n)),
        np.empty(row_size(n)),
    )

    def run():
        run_arrays(ra, ra.x0.copy(), *out)

    return run


_COLD = """
import sys, time
t0 = time.perf_counter()
import adaptarm
from adaptarm.scenario import load_scenario
sys.path.insert(0, {bench!r})
from run import paper
scn = load_scenario(paper(1))
t1 = time.perf_counter()
adaptarm.simulate(scn)
print(time.perf_counter() - t1)
"""


def cold_compile() -> tuple[float, float]:
    """Seconds of the first ``adaptarm.simulate`` of the paper run in a new process with an
    empty cache (``ADAPTARM_CACHE_DIR`` a new folder: the loop is generated and compiled), and
    of the same in a second process with that cache filled."""
    code = _COLD.format(bench=str(ROOT / "benchmarks"))
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(
            os.environ,
            ADAPTARM_CACHE_DIR=tmp,
            NUMBA_CACHE_DIR=str(Path(tmp) / "nb"),
            PYTHONPATH=str(ROOT / "src"),
        )
        times = []
        for _ in range(2):
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            ).stdout
            times.append(float(out.split()[-1]))
    return times[0], times[1]


#: the paper's scenario as it is (continuous: the first run of ``adaptarm paper``, which compiles
#: the law's, the plant's and the post-processing's functions but no loop), then one scenario
#: per kernel set, each as a user first runs it (sampled at 1 kHz, compiled): the paper's arm,
#: the arm with friction columns (examples/real_robot.toml, 90 s), a planar three-link chain, a
#: URDF robot (the Panda, 5 s) and the Panda with a payload change
_COMPILE_CASES = {
    "two-link, continuous (paper.toml as it is, 5 s; no loop)": "paper-continuous",
    "two-link (paper.toml, sampled 5 s)": "paper",
    "two-link + friction (real_robot.toml, 90 s)": "real_robot",
    "two-link, concurrent learning (laws.toml, 8 s)": "laws",
    "planar chain (planar-3link, 5 s)": "planar",
    "URDF (panda.toml, sampled 5 s)": "panda",
    "URDF, payload at 2.5 s (panda.toml, 5 s)": "panda-payload",
}

_COLD_CASE = """
import sys, time
t0 = time.perf_counter()
sys.path.insert(0, {bench!r})
import adaptarm
from run import compile_case
scn = compile_case({case!r})
t1 = time.perf_counter()
res = adaptarm.simulate(scn)
t2 = time.perf_counter()
assert res.solver.get("engine", "continuous") == {engine!r}, res.solver
print(t2 - t0, t2 - t1)
"""


def compile_case(case: str) -> dict:
    """The scenario of one row of :func:`bench_compile`."""
    if case == "paper":
        return paper(1)
    if case == "paper-continuous":  # (the first run of adaptarm paper: the continuous engine)
        return read_toml(ROOT / "examples" / "paper.toml")
    if case == "real_robot":
        return read_toml(REAL_ROBOT_TOML)
    if case == "laws":  # the loop of the built-in laws that probe
        return read_toml(ROOT / "examples" / "laws.toml")
    sampled = dict(mode="sampled", rate_hz=1000.0, substeps=1, duration=5.0, output_dt=0.01)
    if case == "planar":
        return {
            "robot": {"model": "planar-3link"},
            "plant": {"input_scaling": [0.6, 0.6, 0.6]},
            "controller": {"law": "adaptive", "K": [20.0, 10.0, 3.0], "Ki": [5.0, 2.0, 1.0]},
            "trajectory": {
                "kind": "sines",
                "offset": [0.2, -0.3, 0.4],
                "amplitude": [[0.4], [0.3], [0.5]],
                "frequency": [[0.4], [0.6], [0.9]],
            },
            "simulation": sampled,
        }
    raw = read_toml(ROOT / "examples" / "panda.toml")
    for key in ("method", "rtol", "atol", "max_evaluations"):  # continuous-only keys
        raw["simulation"].pop(key, None)
    raw["simulation"].update(sampled)
    if case == "panda-payload":
        raw["plant"]["payload"] = {"at": 2.5, "mass": 1.0, "com": [0.0, 0.0, 0.05]}
    return raw


def bench_compile(with_numba_own: bool) -> list[tuple]:
    """Each kernel set's first compiled run in a new process with an empty cache (the whole
    process, and the simulate call alone), then the same in a second process with that cache
    filled; with ``with_numba_own`` also the first run as Numba compiles on its own: its own
    flags key, its own IR copy in its inliner, its own IR analyses, no dead-instruction
    removal ahead of LLVM's passes, llvmlite's own search of the entry block, the controller
    step inlined into the loop by Numba and no second process (``ADAPTARM_FLAGS_KEY=0``,
    ``ADAPTARM_INLINE_COPY=0``, ``ADAPTARM_IR_ANALYSES=0``, ``ADAPTARM_LLVM_DCE=0``,
    ``ADAPTARM_ENTRY_BLOCK=0``, ``ADAPTARM_LLVM_INLINE=0``, ``ADAPTARM_PREWARM=0``), measured
    in turns with the default."""
    rows = []
    for label, case in _COMPILE_CASES.items():
        engine = "continuous" if case == "paper-continuous" else "compiled"
        code = _COLD_CASE.format(bench=str(ROOT / "benchmarks"), case=case, engine=engine)

        def run(tmp, code=code, **extra):
            env = dict(os.environ, ADAPTARM_CACHE_DIR=tmp, PYTHONPATH=str(ROOT / "src"), **extra)
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "nb")
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True
            )
            if out.returncode:
                return None, out.stderr.strip().splitlines()[-1]
            whole, call = (float(v) for v in out.stdout.split()[-2:])
            return (whole, call), ""

        with tempfile.TemporaryDirectory() as tmp:
            cold, err = run(tmp)
            warm, _ = run(tmp) if cold else (None, "")
        own = None
        if with_numba_own and cold:
            with tempfile.TemporaryDirectory() as tmp:
                own, _ = run(
                    tmp,
                    ADAPTARM_FLAGS_KEY="0",
                    ADAPTARM_INLINE_COPY="0",
                    ADAPTARM_IR_ANALYSES="0",
                    ADAPTARM_LLVM_DCE="0",
                    ADAPTARM_ENTRY_BLOCK="0",
                    ADAPTARM_LLVM_INLINE="0",
                    ADAPTARM_PREWARM="0",
                )
        if cold is None:
            rows.append((label, f"failed: {err}", "", "", ""))
            continue
        rows.append(
            (
                label,
                f"{cold[0]:.1f} s ({cold[1]:.1f} s in simulate)",
                f"{warm[0]:.2f} s" if warm else "",
                f"{own[0]:.1f} s" if own else "",
                "< 10 s" if case == "real_robot" else "< 20 s" if case == "panda" else "",
            )
        )
    return rows


def main_compile(with_numba_own: bool) -> int:
    rows = bench_compile(with_numba_own)
    print_table(
        (
            "first compiled run, new process, empty cache",
            "whole process",
            "second process",
            "Numba on its own (one process)",
            "target",
        ),
        rows,
    )
    return 0 if all(not r[1].startswith("failed") for r in rows) else 1


def print_table(head, rows):
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]

    def line(r):
        cells = (str(c).ljust(w) for c, w in zip(r, widths, strict=True))
        return "| " + " | ".join(cells) + " |"

    print(line(head))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print(line(r))


def main_c(repeats: int) -> int:
    """The table against the C loop; exit 1 when the C loop and adaptarm disagree."""
    rows, notes, agreed = bench_c(repeats)
    print_table(
        ("benchmark (median unless the row says min)", "time", "C loop", "ratio to C", "target"),
        rows,
    )
    for note in notes:
        print(note)
    return 0 if agreed else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1,000-run sweep, fewer repeats")
    ap.add_argument("--sweep-runs", type=int, default=None)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--c-only", action="store_true", help="only the table against the C loop")
    ap.add_argument(
        "--compile", action="store_true", help="only the cold-compile table, per kernel set"
    )
    ap.add_argument(
        "--numba-own",
        action="store_true",
        help="with --compile: each first run again as Numba compiles on its own, one process",
    )
    args = ap.parse_args(argv)
    if args.compile:
        return main_compile(args.numba_own)
    repeats, base_repeats = (5, 1) if args.quick else (15, 3)
    if args.c_only:
        return main_c(repeats)
    runs = args.sweep_runs or (1000 if args.quick else 10000)

    rows, base, agree = bench_paper(repeats, base_repeats)
    rows += bench_step(repeats, base / 5001)
    rows += bench_sweep(runs, args.workers, base)
    rows += bench_panda(1 if args.quick else 3)

    head = ("benchmark (median)", "adaptarm", "SciPy baseline", "speed-up", "target")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(5)]

    def line(r):
        cells = (str(c).ljust(w) for c, w in zip(r, widths, strict=True))
        return "| " + " | ".join(cells) + " |"

    print(line(head))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print(line(r))
    print(
        f"\ncompiled vs SciPy baseline (RK45 plant), same scenario: max |q difference| = "
        f"{agree.pop('baseline q'):.1e} rad"
    )
    print(
        "compiled vs adaptarm's Python sampled loop, max differences over 5 s: "
        + ", ".join(f"{k} {v:.1e}" for k, v in agree.items())
    )
    print()
    c_status = main_c(repeats)
    print(
        f"machine: {os.cpu_count()} CPUs, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"adaptarm {adaptarm.__version__}"
    )
    return c_status


if __name__ == "__main__":
    sys.exit(main())
