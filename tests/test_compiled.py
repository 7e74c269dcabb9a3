"""The compiled closed loop against the Python/NumPy sampled loop, and its kernels against
independent expressions of the paper's equations."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.batch import flatten_metrics, run_batch
from adaptarm.control import kernels as laws
from adaptarm.control.adaptive import AdaptiveController
from adaptarm.control.filters import ErrorFilter
from adaptarm.errors import ScenarioError
from adaptarm.jit.capability import supports
from adaptarm.models import TwoLinkPlanar
from adaptarm.plants import AnalyticPlant
from adaptarm.scenario import build, load_scenario
from adaptarm.simulation.compiled.engine import simulate_compiled
from adaptarm.simulation.sampled import simulate_sampled
from adaptarm.trajectories import Sines

PHAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]
PAPER = dict(
    controller=dict(K=[20.0, 20.0], Ki=[5.0, 5.0], gamma=0.5, initial_parameters=PHAT0),
    plant=dict(input_scaling=[0.6, 0.6]),
    trajectory=dict(qf=[1.0, 2.0], tf=1.0),
    simulation=dict(mode="sampled", duration=1.5, rate_hz=1000.0),
)


def _both(plant, controller, trajectory, **kw):
    return (
        simulate_compiled(plant, controller, trajectory, **kw),
        simulate_sampled(plant, controller, trajectory, **kw),
    )


def _max_diff(a, b, keys=("q", "qd", "e", "r", "tau", "P_hat", "z", "V", "q_d", "qd_d", "qdd_d")):
    return {k: float(np.max(np.abs(getattr(a, k) - getattr(b, k)))) for k in keys}


def test_paper_scenario_matches_sampled_loop():
    """Paper's adaptive run across the cubic's breakpoint t_f = 1 s: the compiled loop and
    simulate_sampled agree to rounding (measured: q 2e-16 rad, tau 7e-14 N m over 5 s)."""
    scn = load_scenario(PAPER)
    o = build(scn)
    kw = dict(duration=1.5, rate_hz=1000.0, output_dt=1e-3, substeps=4)
    fast, ref = _both(o.plant, o.controller, o.trajectory, **kw)
    d = _max_diff(fast, ref)
    assert d["q"] < 1e-12 and d["qd"] < 1e-11 and d["P_hat"] < 1e-11, d
    assert d["tau"] < 1e-9 and d["V"] < 1e-11 and d["q_d"] == 0.0, d
    np.testing.assert_array_equal(fast.t, ref.t)
    assert fast.solver["nfev"] == ref.solver["nfev"]
    # the same metrics.json, to rounding
    mf, mr = flatten_metrics(fast.metrics()), flatten_metrics(ref.metrics())
    for k in mr:
        if isinstance(mr[k], str):
            assert mf[k] == mr[k]
        else:
            np.testing.assert_allclose(mf[k], mr[k], rtol=1e-9, atol=1e-12, err_msg=k)


def test_general_filter_full_gamma_and_frozen_law_match():
    """A second-order H(s) (filter state x_f), a full Gamma and the non-adaptive law, on a
    persistently exciting trajectory with output every 2nd sample."""
    model = TwoLinkPlanar.paper()
    plant = AnalyticPlant(model, [0.8, 1.3])
    filt = ErrorFilter.transfer_functions(
        [[1.0, 3.0], [1.0, 2.0]], [[1.0, 8.0, 12.0], [1.0, 7.0, 10.0]]
    )
    rng = np.random.default_rng(3)
    Gamma = np.zeros((8, 8))  # full within each row's block (Theorem 3.1 needs no coupling)
    for blk in model.blocks:
        M = rng.normal(size=(blk.stop - blk.start,) * 2)
        Gamma[blk, blk] = 0.05 * (M @ M.T) + 0.2 * np.eye(blk.stop - blk.start)
    traj = Sines([0.2, -0.3], [[0.5, 0.2], [0.4]], [[0.4, 1.1], [0.7]])
    kw = dict(duration=0.6, rate_hz=500.0, output_dt=2e-3, substeps=2, initial_q=[0.1, -0.2])
    for ctrl in (
        AdaptiveController(
            model,
            A_hat=[1.1, 0.9],
            K=[[15.0, 1.0], [1.0, 12.0]],
            Ki=[[2.0, 0.5], [0.5, 3.0]],
            Gamma=Gamma,
            P_hat0=PHAT0,
            filter=filt,
        ),
        AdaptiveController(model, K=10.0, P_hat0=PHAT0, filter=filt, adapt=False),
    ):
        fast, ref = _both(plant, ctrl, traj, **kw)
        d = _max_diff(fast, ref, keys=("q", "qd", "e", "r", "tau", "P_hat", "z"))
        assert max(d.values()) < 1e-10, d
        np.testing.assert_allclose(fast.V, ref.V, rtol=1e-10, atol=1e-12, equal_nan=True)
        # a full Ki with A A_hat^-1 not a multiple of I, or no adaptation: V is undefined
        assert np.all(np.isnan(fast.V))


def test_generated_loop_for_a_three_link_chain_matches_sampled_loop():
    """The loop bound to a second model's kernels (generated module, own disk cache)."""
    scn = load_scenario(
        dict(
            robot=dict(model="planar-3link"),
            controller=dict(K=[6.0, 3.0, 1.0], Ki=[1.0, 1.0, 1.0], gamma=0.5),
            plant=dict(input_scaling=[0.6, 0.8, 1.2]),
            trajectory=dict(qf=[0.5, 1.0, -0.5], tf=0.5),
            simulation=dict(mode="sampled", duration=0.8),
        )
    )
    o = build(scn)
    kw = dict(duration=0.8, rate_hz=1000.0, output_dt=1e-3, substeps=2)
    fast, ref = _both(o.plant, o.controller, o.trajectory, **kw)
    assert fast.solver["engine"] == "compiled"
    d = _max_diff(fast, ref)
    assert d["q"] < 1e-12 and d["tau"] < 1e-9 and d["P_hat"] < 1e-11 and d["V"] < 1e-11, d


def test_rk4_substeps_converge_at_fourth_order():
    """The held-torque plant integration is classical RK4: halving the substep divides the
    error (against 64 substeps) by about 2^4."""
    scn = load_scenario(
        dict(PAPER, simulation=dict(mode="sampled", duration=0.5, rate_hz=200.0, output_dt=5e-3))
    )
    o = build(scn)
    kw = dict(duration=0.5, rate_hz=200.0, output_dt=5e-3)
    ref = simulate_compiled(o.plant, o.controller, o.trajectory, substeps=64, **kw).q
    errs = [
        np.abs(
            simulate_compiled(o.plant, o.controller, o.trajectory, substeps=s, **kw).q - ref
        ).max()
        for s in (1, 2, 4)
    ]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.8) and np.all(orders < 4.2), (errs, orders)


def _law_arrays(n, p, **kw):
    z = lambda *shape: np.zeros(shape)  # noqa: E731
    fields = dict(
        law=laws.LAW_ADAPTIVE,
        A_hat_inv=np.ones(n),
        K=z(n, n),
        Ki=z(n, n),
        Kp=z(n, n),
        Kv=z(n, n),
        gamma_mode=laws.GAMMA_FROZEN,
        Gamma=z(p, p),
        robust=laws.ROBUST_NONE,
        robust_gain=0.0,
        P_hat0=z(p),
        lower=z(p),
        upper=z(p),
        eps=z(p),
        width=z(n),
        windup=laws.WINDUP_NONE,
        torque_limit=np.full(n, np.inf),
        c=z(n),
        A_f=z(0, 0),
        B_f=z(0, n),
        C_f=z(n, 0),
        lam_f=0.0,
        kappa=0.0,
        ls=0,
        n_stack=0,
        record_tol=0.0,
        rows=z(n + 1),
        work=z(laws.work_size(n, p)),
    )
    fields.update(kw)
    return laws.LawArrays(**fields)


def test_adaptive_law_kernel_is_eq_17_23():
    """The shared law kernel (interpreted and compiled) against Eqs. (17), (18), (23) and each
    robust modification written with NumPy."""
    rng = np.random.default_rng(0)
    n, p = 3, 7
    Psi, r, z, P_hat = (
        rng.normal(size=(n, p)),
        rng.normal(size=n),
        rng.normal(size=n),
        rng.normal(size=p),
    )
    A_hat_inv = rng.uniform(0.5, 2.0, n)
    K, Ki = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    M = rng.normal(size=(p, p))
    P0 = rng.normal(size=p)
    for mode, Gamma in ((0, np.eye(p)), (1, np.diag(rng.uniform(0.1, 2, p))), (2, M @ M.T)):
        tau_np = A_hat_inv * (Psi @ P_hat + K @ r + Ki @ z)
        L = _law_arrays(n, p, A_hat_inv=A_hat_inv, K=K, Ki=Ki, gamma_mode=mode, Gamma=Gamma)
        cases = [(L, np.zeros(p) if mode == 0 else Gamma @ (Psi.T @ r))]
        if mode:
            w = np.abs(r) * np.array([0.5, 2.0, 0.9])
            cases += [
                (
                    L._replace(robust=laws.ROBUST_SIGMA, robust_gain=0.3, P_hat0=P0),
                    Gamma @ (Psi.T @ r - 0.3 * (P_hat - P0)),
                ),
                (
                    L._replace(robust=laws.ROBUST_EMOD, robust_gain=0.2, P_hat0=P0),
                    Gamma @ (Psi.T @ r - 0.2 * np.linalg.norm(r) * (P_hat - P0)),
                ),
                (
                    L._replace(robust=laws.ROBUST_DEADZONE, width=w),
                    Gamma @ (Psi.T @ (r - np.clip(r, -w, w))),
                ),
            ]
        for La, dP_np in cases:
            for fn in (laws.adaptive_law, laws.adaptive_law_jit):
                tau, dz, dP = np.empty(n), np.empty(n), np.empty(p)
                fn(Psi, r, z, P_hat, *laws.adaptive_args(La), tau, dz, dP)
                np.testing.assert_allclose(tau, tau_np, rtol=1e-13, atol=1e-13)
                np.testing.assert_allclose(dP, dP_np, rtol=1e-13, atol=1e-13)
                np.testing.assert_array_equal(dz, r)


def test_anti_windup_and_projection_in_the_law_kernel():
    """Conditional integration stops z' exactly where |tau_i| > limit and r_i Ki_ii tau_i > 0;
    the projected rate vanishes outward on the box boundary and is unchanged inside."""
    rng = np.random.default_rng(5)
    n, p = 2, 4
    Psi, P_hat = rng.normal(size=(n, p)), rng.uniform(0.5, 1.5, p)
    Ki = np.diag([2.0, 3.0])
    limit = np.array([0.1, 100.0])
    for r in (np.array([1.0, 1.0]), np.array([-1.0, 0.5])):
        z = np.sign(r) * 5.0
        L = _law_arrays(
            n,
            p,
            K=np.eye(n),
            Ki=Ki,
            windup=laws.WINDUP_CONDITIONAL,
            torque_limit=limit,
            gamma_mode=laws.GAMMA_DIAGONAL,
            Gamma=np.eye(p),
        )
        tau, dz, dP = np.empty(n), np.empty(n), np.empty(p)
        laws.adaptive_law_jit(Psi, r, z, P_hat, *laws.adaptive_args(L), tau, dz, dP)
        wind = (np.abs(tau) > limit) & (r * np.diag(Ki) * tau > 0)
        assert wind[0] and not wind[1]
        np.testing.assert_array_equal(dz, np.where(wind, 0.0, r))
    lower, upper = np.zeros(p), P_hat.copy()
    upper[:2] += 1.0  # parameters 2, 3 sit on their upper bound
    eps = 1e-3 * (upper - lower)
    L = _law_arrays(
        n,
        p,
        gamma_mode=laws.GAMMA_DIAGONAL,
        Gamma=np.eye(p),
        robust=laws.ROBUST_PROJECTION,
        lower=lower,
        upper=upper,
        eps=eps,
    )
    r = np.array([0.7, -0.4])
    tau, dz, dP = np.empty(n), np.empty(n), np.empty(p)
    laws.adaptive_law_jit(Psi, r, np.zeros(n), P_hat, *laws.adaptive_args(L), tau, dz, dP)
    free = Psi.T @ r
    np.testing.assert_allclose(dP[:2], free[:2], rtol=1e-14)
    np.testing.assert_array_equal(dP[2:], np.where(free[2:] > 0, 0.0, free[2:]))


def test_filter_kernel_matches_error_filter():
    """filter_signals against the ErrorFilter methods (Eqs. 1-3) for first- and second-order H."""
    rng = np.random.default_rng(1)
    for filt in (
        ErrorFilter.first_order([3.0, 5.0], 2),
        ErrorFilter.transfer_functions(
            [[1.0, 3.0], [1.0, 2.0]], [[1.0, 8.0, 12.0], [1.0, 7.0, 10.0]]
        ),
    ):
        q, qd, q_d, qd_d, qdd_d = rng.normal(size=(5, 2))
        x_f = rng.normal(size=filt.order)
        sig, dx_f = np.empty((5, 2)), np.empty(filt.order)
        laws.filter_signals_jit(
            q, qd, q_d, qd_d, qdd_d, x_f, filt.c, filt.A_f, filt.B_f, filt.C_f, *sig, dx_f
        )
        # Eqs. (1)-(3) in NumPy: r = e' + c e + C_f x_f, x_f' = A_f x_f + B_f e, ...
        e, ed = q_d - q, qd_d - qd
        dx_np = filt.A_f @ x_f + filt.B_f @ e
        r = ed + filt.c * e + filt.C_f @ x_f
        qr_d = qd_d + filt.c * e + filt.C_f @ x_f
        qr_dd = qdd_d + filt.c * ed + filt.C_f @ dx_np
        np.testing.assert_allclose(sig, [e, ed, r, qr_d, qr_dd], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dx_f, dx_np, rtol=1e-13, atol=1e-13)


def test_spd_solve():
    from adaptarm.plants.dynamics import spd_solve_jit

    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 7):
        M = rng.normal(size=(n, n))
        D = M @ M.T + 0.1 * np.eye(n)
        b, out = rng.normal(size=n), np.empty(n)
        assert spd_solve_jit(D, b, np.empty((n, n)), out)
        np.testing.assert_allclose(D @ out, b, rtol=1e-10, atol=1e-10)
    assert not spd_solve_jit(np.diag([1.0, -1.0]), np.ones(2), np.empty((2, 2)), np.empty(2))


def test_engine_selection():
    res = adaptarm.simulate(PAPER)
    assert res.solver["engine"] == "compiled"
    py = copy.deepcopy(PAPER)
    py["simulation"]["engine"] = "python"
    assert adaptarm.simulate(py).solver["engine"] == "python"
    ct = copy.deepcopy(PAPER)
    ct["controller"] = dict(law="computed-torque", Kp=100.0, Kv=20.0)
    ct["simulation"]["duration"] = 0.05
    assert adaptarm.simulate(ct).solver["engine"] == "compiled"  # Eq. (14) has its kernel
    with pytest.raises(ScenarioError, match="simulation.engine"):
        load_scenario(dict(PAPER, simulation=dict(mode="sampled", engine="fast")))
    with pytest.raises(ScenarioError, match="simulation.engine"):
        load_scenario(dict(PAPER, simulation=dict(mode="sampled", engine="scipy")))
    o = build(load_scenario(PAPER))
    assert supports(o.plant, o.controller) is None
    assert "sampled-data only" in supports(o.plant, o.controller, mode="continuous")

    class Variant(AdaptiveController):  # a subclass with its own law is not the kernel
        def evaluate(self, t, q, qd, ref, x):
            return super().evaluate(t, q, qd, ref, x)

    class Quiet(AdaptiveController):  # a subclass that declares nothing either
        pass

    assert "Variant" in supports(o.plant, Variant(o.model, K=10.0, P_hat0=PHAT0))
    assert "Quiet" in supports(o.plant, Quiet(o.model, K=10.0, P_hat0=PHAT0))
    # faults, friction and sensors are kernels now: the compiled loop runs them
    for section, extra in (
        ("plant", {"noise": {"position": 1e-4, "velocity": 1e-3, "seed": 1}}),
        ("plant", {"delay_samples": 1}),
        ("plant", {"torque_limit": [30.0, 30.0]}),
        ("plant", {"viscous": [0.1, 0.1]}),
    ):
        s = copy.deepcopy(PAPER)
        s["simulation"]["duration"] = 0.05
        s[section].update(extra)
        assert adaptarm.simulate(s).solver["engine"] == "compiled", extra
    s = copy.deepcopy(PAPER)  # friction columns in the controller too (the friction kernel set)
    s["simulation"]["duration"] = 0.05
    s["plant"]["viscous"] = [0.1, 0.1]
    s["controller"].update(friction=True, initial_parameters=[0.0] * 14)
    assert adaptarm.simulate(s).solver["engine"] == "compiled"
    # a plant without kernels (MuJoCo): the Python loop runs it, "compiled" names why not
    pytest.importorskip("mujoco")
    s = copy.deepcopy(PAPER)
    s["simulation"]["duration"] = 0.05
    s["plant"]["engine"] = "mujoco"
    assert adaptarm.simulate(s).solver["engine"] == "python"
    s["simulation"]["engine"] = "compiled"
    with pytest.raises(ScenarioError, match="simulation.engine"):
        adaptarm.simulate(s)


def test_batch_rows_equal_single_runs():
    """A batch gives, bit for bit, the metrics of each run simulated alone (serial or
    threaded), and failed runs are reported, not raised."""
    rng = np.random.default_rng(4)
    scns = []
    for _ in range(6):
        s = copy.deepcopy(PAPER)
        s["simulation"]["duration"] = 0.5
        s["plant"]["input_scaling"] = rng.uniform(0.3, 1.5, 2).tolist()
        s["controller"]["gamma"] = float(rng.uniform(0.1, 2.0))
        scns.append(s)
    scns[5]["drift_monitor"] = {"tolerance": 0.05}  # needs the history: run alone, same row
    bad = copy.deepcopy(scns[0])
    bad["controller"]["K"] = [-1.0, 1.0]
    scns.append(bad)
    rows = run_batch(scns)
    assert rows == run_batch(scns, parallel=False)
    for s, row in zip(scns[:6], rows[:6], strict=True):  # the 7th: the bad one
        assert row == dict(
            flatten_metrics(adaptarm.simulate(s).metrics()), status="ok", engine="compiled"
        )
    assert rows[-1]["status"].startswith("error: controller") and "K" in rows[-1]["status"]


def test_second_process_loads_compiled_code_from_disk_cache():
    """Compilation is cached on disk: a fresh process finds the loop kernel in the cache."""
    adaptarm.simulate(PAPER)  # make sure the cache is filled
    code = (
        "import adaptarm; from adaptarm.simulation.compiled.engine import loop_module;"
        f"adaptarm.simulate({PAPER!r});"
        "f = loop_module('adaptarm.models.kernels_two_link').sample_loop;"
        "print(sum(f.stats.cache_misses.values()), sum(f.stats.cache_hits.values()))"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    assert out == ["0", "1"], out


def test_a_second_process_compiles_nothing_for_a_run_with_every_fault():
    """Every compiled function a run calls, the loop and what the Result and the drift monitor
    compute around it (the A(t) series of a changing A among them), is loaded from the disk
    cache in a second process: Numba compiles nothing there (a function it cannot cache, a
    closure say, would compile in every process)."""
    from pathlib import Path

    from adaptarm.scenario import read_toml

    raw = read_toml(Path(__file__).resolve().parents[1] / "examples" / "real_robot.toml")
    raw["simulation"]["duration"] = 1.0
    raw["plant"]["input_scaling_change"]["at"] = 0.5
    assert adaptarm.simulate(raw).solver["engine"] == "compiled"  # the cache filled
    code = (
        "import json, sys\n"
        "from numba.core import event\n"
        "seen = []\n"
        "class Listener(event.Listener):\n"
        "    def on_start(self, ev): seen.append(str(ev.data['dispatcher'].py_func.__qualname__))\n"
        "    def on_end(self, ev): pass\n"
        "event.register('numba:compile', Listener())\n"
        "import adaptarm\n"
        "res = adaptarm.simulate(json.loads(sys.argv[1]))\n"
        "print(json.dumps([res.extra['input_scaling'].shape[0], seen]))\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), ADAPTARM_PREWARM="0")
    import json

    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(raw)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stdout
    rows, compiled = json.loads(out.splitlines()[-1])
    assert rows > 1 and compiled == []


def test_loop_module_name_follows_the_sources(tmp_path):
    """An edited kernel gets a new loop module (so never a stale disk cache): the package is
    copied, a kernel edited in the copy, and the copy names its loop module in a subprocess."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from adaptarm.jit.binding import source_digest
    from adaptarm.simulation.compiled import _loop
    from adaptarm.simulation.compiled.engine import loop_module

    kernels = "adaptarm.models.kernels_two_link"
    mod = loop_module(kernels)
    assert mod.__name__.startswith("adaptarm_loop_adaptarm_models_kernels_two_link_")
    # its digest: the loop's own sources, then its bound step's line (the step's digest)
    assert not mod.__name__.endswith(source_digest(kernels, _loop))
    assert mod.sample_loop._cache.__class__.__name__ != "NullCache"

    pkg = tmp_path / "src" / "adaptarm"
    shutil.copytree(
        Path(adaptarm.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__")
    )
    env = dict(
        os.environ, PYTHONPATH=str(tmp_path / "src"), ADAPTARM_CACHE_DIR=str(tmp_path / "cache")
    )
    code = (
        "import adaptarm; from adaptarm.simulation.compiled.engine import loop_module; "
        f"print(adaptarm.__file__); print(loop_module({kernels!r}).__name__)"
    )

    def name_in_copy():
        out = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        assert out[0] == str(pkg / "__init__.py")  # the copy, not the installed package
        return out[1]

    # an edit of a kernel's code: the paper's arm's gravity kernel gets one more statement
    src = pkg / "models" / "kernels_two_link.py"
    text = src.read_text()
    line = "    _gravity(q, P, out)\n"
    assert text.count(line) == 1
    src.write_text(text.replace(line, line + "    out *= 1.0\n"))
    after_kernel = name_in_copy()
    assert after_kernel != mod.__name__
    # an edit of the model module the loop inlines gives yet another module
    model_src = pkg / "models" / "two_link.py"
    model_src.write_text(model_src.read_text() + "\n# edited\n")
    after_model = name_in_copy()
    assert len({mod.__name__, after_kernel, after_model}) == 3
    # an edit of a built-in law's file, which the loop's own sources do not import: its step
    # (bound to the law slot) is new, and so the loop is
    laws_src = pkg / "control" / "laws.py"
    laws_src.write_text(laws_src.read_text() + "\n# edited\n")
    after_law = name_in_copy()
    assert len({mod.__name__, after_kernel, after_model, after_law}) == 4
    shutil.copy(Path(adaptarm.__file__).parent / "control" / "laws.py", laws_src)
    # and the untouched sources give back the module the package uses
    src.write_text(text)
    shutil.copy(Path(adaptarm.__file__).parent / "models" / "two_link.py", model_src)
    assert name_in_copy() == mod.__name__
    # an edit of a module that neither the loop nor the laws import (the scenario checks,
    # the sweep) compiles nothing anew: the same module
    for rel in ("scenario/schema.py", "sweep.py"):
        (pkg / rel).write_text((pkg / rel).read_text() + "\n# edited\n")
    assert name_in_copy() == mod.__name__


def test_kernel_sources_are_exactly_the_dependencies():
    """Each kernel set's cache key hashes the sources it imports, transitively, and no others
    (so editing one model's kernels does not recompile another model's loop)."""
    from adaptarm.jit.binding import kernel_sources
    from adaptarm.simulation.compiled import _loop

    two = {f.name for f in kernel_sources("adaptarm.models.kernels_two_link", _loop)}
    chain = {f.name for f in kernel_sources("adaptarm.models.kernels_planar_chain", _loop)}
    # the loop, the controller's step it inlines (its STEP import is followed), their kernels
    common = {"_loop.py", "_step.py", "kernels.py", "summary.py", "stack.py"}
    assert common | {"kernels_two_link.py", "two_link.py"} <= two
    assert common | {"kernels_planar_chain.py", "planar_chain.py"} <= chain
    for other in ("planar_chain.py", "kernels_planar_chain.py"):
        assert other not in two
    for other in ("two_link.py", "kernels_two_link.py"):
        assert other not in chain
    for unrelated in ("engine.py", "adaptive.py", "scenario.py", "sampled.py"):
        assert unrelated not in two | chain


def test_the_imports_of_a_source_are_remembered_until_it_is_written_again(tmp_path, monkeypatch):
    """What a source imports is parsed once, then read back (another process too: from the
    cache folder) while the file is untouched; a file written anew with the same size and
    modification time is parsed again (its change time moves)."""
    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(binding, "_IMPORTS", None)
    src = tmp_path / "gen.py"
    src.write_text("from adaptarm.fields import plain\n")
    st = src.stat()
    assert binding.source_closure([src])[0] == src
    assert binding._adaptarm_imports(src) == ["adaptarm.fields", "adaptarm.fields.plain"]
    assert (tmp_path / "cache" / "loops" / "imports.json").is_file()
    monkeypatch.setattr(binding, "_IMPORTS", None)  # as a new process finds it

    def no_parse(path):
        raise AssertionError(f"{path} parsed again")

    with monkeypatch.context() as m:
        m.setattr(binding, "_parse_imports", no_parse)
        assert binding._adaptarm_imports(src) == ["adaptarm.fields", "adaptarm.fields.plain"]
    time.sleep(0.01)
    tmp = tmp_path / "gen.new"
    tmp.write_text("from adaptarm.errors import plain\n")  # the same size
    os.utime(tmp, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(tmp, src)
    assert src.stat().st_size == st.st_size and src.stat().st_mtime_ns == st.st_mtime_ns
    assert binding._adaptarm_imports(src) == ["adaptarm.errors", "adaptarm.errors.plain"]


def test_the_imports_are_found_wherever_a_statement_can_stand(tmp_path):
    """The statements' walk finds every import that a walk of the whole tree finds: in each of
    adaptarm's sources, and in a file with imports in every kind of nested block."""
    import ast
    from pathlib import Path

    from adaptarm.jit import binding

    nested = tmp_path / "nested.py"
    nested.write_text(
        "import adaptarm.a\n"
        "def f():\n    import adaptarm.b\n    class C:\n        import adaptarm.c\n"
        "if x:\n    pass\nelse:\n    from adaptarm import d\n"
        "for i in y:\n    pass\nelse:\n    import adaptarm.e\n"
        "while z:\n    import adaptarm.f\n"
        "with w:\n    import adaptarm.g\n"
        "try:\n    import adaptarm.h\nexcept E:\n    import adaptarm.i\n"
        "finally:\n    import adaptarm.j\n"
        "match v:\n    case 1:\n        import adaptarm.k\n"
        "async def g():\n    async with w:\n        import adaptarm.l\n"
    )
    root = Path(binding.__file__).resolve().parents[1]
    for path in [nested, *sorted(root.rglob("*.py"))]:
        tree = ast.parse(path.read_text())

        def found(nodes):
            kinds = ast.Import | ast.ImportFrom
            return sorted((n.lineno, n.col_offset) for n in nodes if isinstance(n, kinds))

        assert found(binding._statements(tree.body)) == found(ast.walk(tree)), path
    got = binding._parse_imports(nested)
    assert {m for m in got if m.count(".") == 1} == {f"adaptarm.{c}" for c in "abcdefghijkl"}


def test_a_cache_file_that_cannot_be_replaced_leaves_nothing_behind(tmp_path, monkeypatch):
    """A folder where the remembered imports' file should be (or a full disk): the imports
    are parsed as before, and no temporary file is left in the cache folder."""
    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(binding, "_IMPORTS", None)
    (tmp_path / "loops" / "imports.json").mkdir(parents=True)
    src = tmp_path / "gen.py"
    src.write_text("from adaptarm.fields import plain\n")
    assert binding.source_closure([src])[0] == src
    assert sorted(p.name for p in (tmp_path / "loops").iterdir()) == ["imports.json"]


def test_stale_generated_files_are_removed(tmp_path):
    """A newer digest of a kernel set removes the generated files and Numba cache entries of
    the digests used longest ago (all but the KEEP_VERSIONS used last, which another install
    sharing the cache folder may still run), and leaves other kernel sets alone."""
    import os

    from adaptarm.jit.binding import KEEP_VERSIONS, _remove_stale

    prefix = "adaptarm_loop_adaptarm_compiled_kernels_two_link_"
    (tmp_path / "__pycache__").mkdir()
    olds = [prefix + f"{k:016x}" for k in range(KEEP_VERSIONS + 2)]  # used longest ago first
    new = prefix + "fedcba9876543210"
    other = "adaptarm_loop_adaptarm_compiled_kernels_planar_chain_0123456789abcdef"
    for k, stem in enumerate([*olds, new, other]):
        (tmp_path / f"{stem}.py").write_text("")
        (tmp_path / f"{stem}.used").write_text("")
        (tmp_path / f"{stem}.sample_loop.lock").write_text("")
        (tmp_path / "__pycache__" / f"{stem}.simulate_run-1.py311.nbi").write_text("")
        os.utime(tmp_path / f"{stem}.used", (1e9 + k, 1e9 + k))
    # the module's own time says nothing: the first was written last, but used longest ago
    os.utime(tmp_path / f"{olds[0]}.py", (2e9, 2e9))
    _remove_stale(tmp_path, prefix, new)
    left = {p.name for p in tmp_path.rglob("*") if p.is_file()}
    kept = [*olds[-KEEP_VERSIONS:], new, other]
    assert left == {
        name
        for stem in kept
        for name in (
            f"{stem}.py",
            f"{stem}.used",
            f"{stem}.sample_loop.lock",
            f"{stem}.simulate_run-1.py311.nbi",
        )
    }


def test_a_second_version_in_one_cache_folder_keeps_the_first_compiled(tmp_path, monkeypatch):
    """Two versions of a kernel set's loop (two installs or checkouts sharing a cache folder)
    each keep their generated module and its Numba cache: switching back to the first finds
    its module as it was (its time stamp, which Numba's cache checks, untouched)."""
    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path))
    prefix = "adaptarm_test_family_"
    text = "X = {}\n"
    first = binding.install(prefix + "1" * 16, text.format(1), prefix)
    path = Path(first.__file__)
    stamp = path.stat().st_mtime_ns
    binding.install(prefix + "2" * 16, text.format(2), prefix)
    assert path.exists()
    again = binding.install(prefix + "1" * 16, text.format(1), prefix)
    assert again.X == 1 and path.stat().st_mtime_ns == stamp


def test_a_cache_folder_that_takes_no_new_file_still_serves_its_modules(tmp_path, monkeypatch):
    """A generated module already in a cache folder that cannot take the file marking its use
    (a read-only folder filled beforehand) is imported as before."""
    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path))
    prefix = "adaptarm_test_readonly_"
    binding.install(prefix + "1" * 16, "X = 1\n", prefix)
    del sys.modules[prefix + "1" * 16]

    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "touch", refuse)
    assert binding.install(prefix + "1" * 16, "X = 1\n", prefix).X == 1


def test_batch_runs_every_law_compiled():
    """Robust modifications, computed torque and the non-adaptive law run in one compiled batch
    group (their options are numbers in the stacked law arrays) and give each run's metrics."""
    variants = [
        {"robust": {"kind": "sigma", "sigma": 0.1}},
        {"robust": {"kind": "e-mod", "nu": 0.2}},
        {
            "robust": {
                "kind": "projection",
                "lower": [0.1] * 8,
                "upper": [2.05, 1.05, 0.55, 3.05, 1.65, 1.05, 0.55, 1.65],
            }
        },
        {"robust": {"kind": "deadzone", "width": 0.05}},
        {"law": "non-adaptive"},
        {"law": "computed-torque", "Kp": 100.0, "Kv": 20.0},
    ]
    scns = []
    for extra in variants:
        s = copy.deepcopy(PAPER)
        s["simulation"]["duration"] = 0.3
        if extra.get("law") == "computed-torque":
            s["controller"] = dict(extra)
        else:
            s["controller"].update(extra)
            if extra.get("law") == "non-adaptive":  # P_hat frozen: no adaptation gain
                del s["controller"]["gamma"]
        scns.append(s)
    rows = run_batch(scns, parallel=False)
    for s, row in zip(scns, rows, strict=True):
        single = adaptarm.simulate(s)
        assert single.solver["engine"] == "compiled"
        assert row == dict(flatten_metrics(single.metrics()), status="ok", engine="compiled")


def test_a_batch_member_has_the_types_of_a_single_run():
    """The arrays a batch stacks give each member exactly the Numba types of the same run
    alone (read-only law arrays with a writable work array, a read-only P), so the batch runs
    the single run's compiled loop instead of compiling a second signature of it."""
    import numba

    from adaptarm.control.kernels import stack_laws
    from adaptarm.scenario import build, load_scenario
    from adaptarm.simulation.compiled.engine import pack_run

    o = build(load_scenario(PAPER))
    ra = pack_run(
        o.plant,
        o.controller,
        o.trajectory,
        duration=0.01,
        rate_hz=1000.0,
        output_dt=1e-3,
        substeps=1,
    )
    S = stack_laws([ra.law, ra.law])
    for name, one in zip(ra.law._fields, ra.law, strict=True):
        member = getattr(S, name)[1]
        assert numba.typeof(member) == numba.typeof(one), name
        np.testing.assert_array_equal(member, one)
    assert not ra.P.flags.writeable  # the batch passes its stacked P read-only to match


def test_stack_arrays_are_fixed_shape_c_arrays_of_the_frame():
    import numba

    from adaptarm.jit.stack import stack_array

    make = stack_array((3, 2))

    @numba.njit
    def fill(x):
        W = make()
        for i in range(3):
            for j in range(2):
                W[i, j] = x * (2 * i + j)
        row = W[1]  # a view of the frame's memory
        row[0] += 0.5
        out = np.empty((3, 2))
        out[:] = W
        return out, W.shape, W.strides

    out, shape, strides = fill(1.0)
    np.testing.assert_array_equal(out, [[0.0, 1.0], [2.5, 3.0], [4.0, 5.0]])
    assert shape == (3, 2) and strides == (16, 8)
    for bad in ((), (0, 2), (2, -1)):
        with pytest.raises(ValueError, match="shape"):
            stack_array(bad)


def test_only_a_fixed_size_kernel_set_runs_on_stack_arrays():
    """The two-link set fixes (n, p) = (2, 8), so its loop keeps its work in the frame; the
    planar chain's (any n) does not. Both agree with the Python loop (tests above)."""
    from adaptarm.models import PlanarChain
    from adaptarm.models.kernels import kernels_for
    from adaptarm.simulation.compiled.engine import loop_module

    two = loop_module(kernels_for(TwoLinkPlanar.paper()))
    assert two._FIXED and (two._N, two._P) == (2, 8)
    chain = loop_module(kernels_for(PlanarChain.example(3)))
    assert not chain._FIXED


def test_the_compile_announcement_quotes_the_last_compile_of_its_family(tmp_path, monkeypatch):
    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path))
    loop = "adaptarm_loop_adaptarm_models_kernels_two_link_"
    assert binding._compile_estimate(loop + "0123456789abcdef") == binding.FIRST_COMPILE
    binding.cache_dir().mkdir(parents=True)
    binding._record_compile(loop + "0123456789abcdef", 23.44)
    binding._record_compile("adaptarm_step_adaptarm_models_kernels_urdf_fedcba9876543210", 41.0)
    # the same family under a newer digest (edited sources), another family, none
    assert binding._compile_estimate(loop + "ffffffffffffffff") == (
        "the last compile of it here took 23 s"
    )
    other = "adaptarm_loop_adaptarm_models_kernels_planar_chain_0000000000000000"
    assert binding._compile_estimate(other) == "compiles here took up to 41 s"
    # one function's compile, or a module's of under a second, is no estimate of another's
    binding._compile_times_file().write_text(
        '{"adaptarm_step_adaptarm_models_kernels_two_link.regressor_grid": 57.0,'
        ' "adaptarm_law_builtin_adaptive": 0.3}'
    )
    assert binding._compile_estimate(other) == binding.FIRST_COMPILE
    assert not list(binding.cache_dir().glob("*.tmp"))  # written atomically
    # a damaged record is no record
    binding._compile_times_file().write_text("{not json")
    assert binding._compile_estimate(loop + "ffffffffffffffff") == binding.FIRST_COMPILE
    binding._compile_times_file().write_text('{"x": "nan", "y": -1, "z": 1e400}')
    assert binding._compile_estimate(other) == binding.FIRST_COMPILE
