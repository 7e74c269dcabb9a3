"""A URDF robot's recursions compiled in a second process beside the loop (adaptarm.jit.prewarm):
with the argument types the loop gives them, into the cache the loop's compile reads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

pytest.importorskip("pinocchio")

from adaptarm.jit import prewarm  # noqa: E402
from adaptarm.models import get_model  # noqa: E402
from adaptarm.models import kernels_urdf as KU  # noqa: E402
from adaptarm.models import urdf_kernels as K  # noqa: E402


@numba.njit
def _as_the_loop_calls(Wn, Wnn, Psi, P, geom):
    # the loop's calls: rows of its work arrays, D a matrix of its (3, n, n) stack
    KU.mass_bias(Wn[0], Wn[1], P, geom, Wnn[0], Wn[20])
    KU.mass_matrix(Wn[0], P, geom, Wnn[0])
    KU.regressor(Wn[26], Wn[27], Wn[7], Wn[8], geom, Psi)
    return Wnn[0, 0, 0]


def _geom():
    robot = get_model("ur5")
    return robot, K.kernel_arrays(robot)


def test_the_hook_compiles_the_signatures_the_loop_calls():
    robot, geom = _geom()
    g = KU.workspace.py_func(geom)
    n, p = robot.dof, robot.n_parameters
    Wn = np.zeros((33, n))
    Wn[0] = 0.3
    _as_the_loop_calls(Wn, np.zeros((3, n, n)), np.zeros((n, p)), np.zeros(p), g)
    loop_sigs = {f: set(f.signatures) for f in (K.mass_and_bias, K.mass_matrix, K.regressor)}
    KU.prewarm(geom)
    for f, sigs in loop_sigs.items():
        assert sigs and set(f.signatures) == sigs, f.py_func.__name__  # nothing new compiled


_ENTRY = "adaptarm.simulation.compiled.engine:warm_first_run"


def test_the_second_process_fills_the_cache(tmp_path, monkeypatch):
    robot, geom = _geom()
    cache = tmp_path / "nb"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))  # the child's cache only
    monkeypatch.setattr(prewarm, "_STARTED", set())
    monkeypatch.setattr(prewarm, "usable_cores", lambda: 2)
    monkeypatch.setattr(prewarm, "others_busy", lambda: 0.0)
    ks = "adaptarm.models.kernels_urdf"
    args = (ks, geom, ks, geom, robot.dof, robot.n_parameters)
    proc = prewarm.start(_ENTRY, *args)
    assert proc is not None
    assert proc.wait(timeout=600) == 0
    for name in (
        "urdf_kernels.mass_and_bias",
        "urdf_kernels.mass_matrix",
        "urdf_kernels.regressor",
        "trajectories._sines_kernel",
        "trajectories._waypoints_kernel",
        "summary.metrics_of",
        "regressor_grid",
    ):
        assert list(cache.rglob(f"*{name}-*.nbi")), name
    # once per entry and process, and never where it is turned off
    assert prewarm.start(_ENTRY, *args) is None
    monkeypatch.setattr(prewarm, "_STARTED", set())
    monkeypatch.setenv("ADAPTARM_PREWARM", "0")
    assert prewarm.start(_ENTRY, *args) is None
    # nor where the machine's other core is busy, unless asked for
    monkeypatch.delenv("ADAPTARM_PREWARM")
    monkeypatch.setattr(prewarm, "others_busy", lambda: 0.8)
    assert prewarm.start(_ENTRY, *args) is None
    monkeypatch.setattr(prewarm, "usable_cores", lambda: 1)
    monkeypatch.setenv("ADAPTARM_PREWARM", "1")
    assert prewarm.start(_ENTRY, *args) is None


def test_read_only_arrays_come_back_read_only():
    _, geom = _geom()
    back = prewarm._restore(type(geom)(*(np.array(a) for a in geom)), prewarm._flags(geom))
    assert [a.flags.writeable for a in back] == [a.flags.writeable for a in geom]
    assert not all(a.flags.writeable for a in geom)


def test_a_bad_payload_exits_with_status_2():
    out = subprocess.run(
        [sys.executable, "-m", "adaptarm.jit.prewarm"],
        input=b"not a pickle",
        capture_output=True,
        env=dict(os.environ),
        timeout=120,
    )
    assert out.returncode == 2 and not out.stderr


#: the first lines of a first run's script: the second process is run to its end before the
#: run goes on (then nothing is left to race)
_WAIT_FOR_THE_SECOND = """
import sys, json
from adaptarm.jit import prewarm
start = prewarm.start
def start_and_wait(*a):
    proc = start(*a)
    assert proc is not None and proc.wait(timeout=600) == 0, proc
    return proc
"""

_FIRST_RUN = (
    _WAIT_FOR_THE_SECOND
    + """
prewarm.start = start_and_wait
import adaptarm.simulation.compiled.engine as engine
engine.start_prewarm = start_and_wait
from adaptarm.scenario import read_toml
import adaptarm
scn = read_toml(sys.argv[1])
scn["simulation"]["duration"] = 1.0
scn["plant"]["input_scaling_change"]["at"] = 0.5
res = adaptarm.simulate(scn)
res.metrics()
from adaptarm import trajectories as T
from adaptarm.simulation import summary
from adaptarm.control.compiled import step_module
from adaptarm.models.kernels import kernels_for
from adaptarm.models import get_model
from adaptarm.plants import kernels as PK
from adaptarm.simulation.compiled.engine import loop_module
ks = kernels_for(get_model("two-link-paper"))
step = step_module(ks)
fs = [T._cubic_kernel, T._sines_kernel, T._waypoints_kernel, summary.metrics_of,
      step.regressor_grid, step.controller_step, PK.input_scaling_grid]
fs += [loop_module(ks).rk4_hold] if loop_module(ks)._OWN_STEP else []
print(json.dumps({f.py_func.__name__: [len(f._cache_hits), len(f._cache_misses)] for f in fs}))
"""
)


def _first_run(tmp_path, script: str, example: str) -> dict:
    """What ``script`` prints last (JSON), run on ``examples/EXAMPLE`` in a new process with
    empty caches and the second process asked for."""
    import json

    env = dict(
        os.environ,
        ADAPTARM_CACHE_DIR=str(tmp_path),
        NUMBA_CACHE_DIR=str(tmp_path / "nb"),
        ADAPTARM_PREWARM="1",
    )
    toml = os.path.join(os.path.dirname(__file__), "..", "examples", example)
    out = subprocess.run(
        [sys.executable, "-c", script, toml], capture_output=True, text=True, env=env, timeout=900
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_first_run_loads_what_the_second_process_compiled(tmp_path):
    # a first compiled run of the real robot's scenario (drift monitor, metrics) on an empty
    # cache: every function the second process compiled is loaded from the cache, none
    # compiled again (the same argument types)
    stats = _first_run(tmp_path, _FIRST_RUN, "real_robot.toml")
    # the run's trajectory (sines) included: its initial q is found without compiling its
    # kernel (adaptarm.trajectories.flat_start), so the loop loads the second process's;
    # the controller step and the plant's RK4 steps too, with the argument types the loop
    # calls them with
    assert "_sines_kernel" in stats and "controller_step" in stats
    from adaptarm.jit import llvm_inline

    if llvm_inline.available():  # (compiled on their own, else inlined into the loop)
        assert "rk4_hold" in stats
    for name, (hits, misses) in stats.items():
        assert hits >= 1 and misses == 0, (name, hits, misses)


_FIRST_CONTINUOUS_RUN = (
    _WAIT_FOR_THE_SECOND
    + """
import numba.core.dispatcher as nd
import adaptarm.runner as runner
runner.start_prewarm = start_and_wait
from adaptarm.scenario import read_toml
scn = read_toml(sys.argv[1])
scn["simulation"]["duration"] = 1.0
res = runner.simulate(scn)
res.metrics()
used = {}
for mod in list(sys.modules.values()):
    for name, f in list(vars(mod).items()) if mod is not None else ():
        if isinstance(f, nd.Dispatcher) and (f._cache_hits or f._cache_misses):
            used[f"{f.py_func.__module__}.{f.py_func.__name__}"] = [
                sum(f._cache_hits.values()), sum(f._cache_misses.values())]
print(json.dumps(used))
"""
)


@pytest.mark.slow
def test_a_first_continuous_run_loads_what_the_second_process_compiled(tmp_path):
    """A first continuous run (the paper's scenario, its drift monitor and metrics) on an empty
    cache starts the second process (runner.warm_continuous_run); once that one has ended,
    every compiled function the run calls is loaded from the cache, none compiled again: the
    second process compiled each with the run's argument types."""
    used = _first_run(tmp_path, _FIRST_CONTINUOUS_RUN, "paper.toml")
    for part in ("metrics_of", "regressor_grid", "lyapunov_value", "law_signals_py", "_grid"):
        assert any(part in name for name in used), (part, sorted(used))
    compiled = {name: hm for name, hm in used.items() if hm[1]}
    assert not compiled, compiled


_HOLDER = """
import fcntl, sys
fh = open(sys.argv[1], "a")
fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
print("held", flush=True)
sys.stdin.readline()  # until told
"""


def _holder(path):
    """A process that holds the lock file ``path`` until a line on its stdin."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_shared_compile_waits_for_the_process_that_holds_its_lock(tmp_path):
    import threading

    from adaptarm.jit import binding

    path = tmp_path / "m.controller_step.lock"
    proc = _holder(path)
    entered = threading.Event()

    def body():
        with binding._shared_lock(path):
            entered.set()

    thread = threading.Thread(target=body)
    thread.start()
    try:
        assert not entered.wait(0.5)  # the other process holds it: this one waits
        proc.stdin.write("go\n")
        proc.stdin.flush()
        assert entered.wait(30)  # released: the body runs
    finally:
        proc.kill()
        thread.join(30)


def test_a_shared_compile_stops_waiting_and_compiles_here(tmp_path, monkeypatch):
    from adaptarm.jit import binding

    monkeypatch.setattr(binding, "SHARED_WAIT_S", 0.2)
    path = tmp_path / "m.controller_step.lock"
    proc = _holder(path)
    try:
        ran = []
        with binding._shared_lock(path):  # (never released by the holder: given up)
            ran.append(True)
        assert ran == [True]
    finally:
        proc.kill()


def test_the_steps_compile_holds_its_shared_lock():
    # every compile of the step module's controller step (the loop's nested one included) goes
    # through its lock file: a compile asked for while another process holds it waits
    import threading

    from numba import types

    from adaptarm.control.compiled import step_module
    from adaptarm.models.kernels import kernels_for

    step = step_module(kernels_for(get_model("two-link-paper")))
    wrapped = vars(step.controller_step)["compile"]
    step_module(kernels_for(get_model("two-link-paper")))
    assert vars(step.controller_step)["compile"] is wrapped  # (not wrapped twice)
    path = Path(step.__file__).with_suffix(".controller_step.lock")
    proc = _holder(path)
    done = threading.Event()
    errors = []

    def compile_bad():
        try:
            step.controller_step.compile((types.float64,))  # (a wrong signature: fails fast)
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)
        done.set()

    thread = threading.Thread(target=compile_bad)
    thread.start()
    try:
        assert not done.wait(0.5)  # waiting for the lock, not compiling
        proc.stdin.write("go\n")
        proc.stdin.flush()
        assert done.wait(60) and errors  # then it compiles (and the bad signature fails)
    finally:
        proc.kill()
        thread.join(60)
