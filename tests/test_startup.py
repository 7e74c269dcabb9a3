"""A fast start: `import adaptarm`, `adaptarm --help` and `adaptarm robots` load neither NumPy
nor any heavy dependency (benchmarks/startup.py times them); the stored robot table matches
the robots as built."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "numba", "pinocchio", "mujoco", "dask", "pyarrow", "tqdm")


def _loaded_after(code: str) -> list[str]:
    """Heavy modules imported by running ``code`` in a fresh interpreter."""
    script = (
        "import sys, json\n"
        "try:\n"
        + "".join(f"    {line}\n" for line in code.splitlines())
        + "except SystemExit:\n    pass\n"
        f"sys.stderr.write('\\nLOADED ' + json.dumps([m for m in {HEAVY!r} if m in sys.modules]))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stderr.rsplit("LOADED ", 1)[1])


@pytest.mark.parametrize(
    "code",
    [
        "import adaptarm",
        "from adaptarm.cli import main\nmain(['--help'])",
        "from adaptarm.cli import main\nmain(['robots'])",
        "from adaptarm.cli import main\nmain(['run', '--help'])",
    ],
)
def test_fast_paths_import_nothing_heavy(code):
    assert _loaded_after(code) == []


def test_lazy_surface_resolves():
    import adaptarm

    for name in ("Scenario", "load_scenario", "Result", "realtime", "simulate"):
        assert name in dir(adaptarm)
        assert getattr(adaptarm, name) is not None
    from adaptarm.realtime import Controller
    from adaptarm.scenario import load_scenario
    from adaptarm.simulation.result import Result

    assert adaptarm.realtime.Controller is Controller
    assert adaptarm.load_scenario is load_scenario and adaptarm.Result is Result
    with pytest.raises(AttributeError):
        adaptarm.no_such_name  # noqa: B018


def test_stored_robot_table_matches_the_built_robots():
    pytest.importorskip("pinocchio")
    from adaptarm.commands.robots import BUILTIN_TABLE, robot_table

    assert robot_table(compute=True) == list(BUILTIN_TABLE)


def _loop_module_run(cache: Path, numba_cache: Path | None = None) -> tuple[str, str]:
    """(stdout, stderr) of a process that imports the two-link loop module: stdout is the
    folder Numba's cache of its ``sample_loop`` is in."""
    code = (
        "from adaptarm.simulation.compiled.engine import loop_module\n"
        "m = loop_module('adaptarm.models.kernels_two_link')\n"
        "print(m.sample_loop._cache._cache_path)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), ADAPTARM_CACHE_DIR=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    if numba_cache is not None:
        env["NUMBA_CACHE_DIR"] = str(numba_cache)
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip(), proc.stderr


def _loop_module_stderr(cache: Path) -> str:
    return _loop_module_run(cache)[1]


def test_cold_compile_cache_says_it_is_compiling(tmp_path):
    """On a cold Numba cache (no index file beside the generated loop) one line says the loop
    is being compiled; once Numba has written its index, nothing is said."""
    err = _loop_module_stderr(tmp_path)
    assert err.startswith(
        "adaptarm: compiling the closed loop for adaptarm.models.kernels_two_link"
    )
    assert err.count("\n") == 1
    loops = tmp_path / "loops"
    (generated,) = loops.glob("adaptarm_loop_*.py")
    (loops / "__pycache__").mkdir(exist_ok=True)
    # the name Numba gives the index of sample_loop (as it writes it on the first call)
    (loops / "__pycache__" / f"{generated.stem}.sample_loop-169.py311.nbi").write_bytes(b"")
    assert _loop_module_stderr(tmp_path) == ""


def test_compile_announcement_finds_the_index_where_numba_cache_dir_puts_it(tmp_path):
    """With ``NUMBA_CACHE_DIR`` set, Numba keeps its index away from the generated module:
    a warm cache there says nothing (it once said "compiling" on every run)."""
    nb = tmp_path / "numba"
    where, err = _loop_module_run(tmp_path / "c", nb)
    assert err.startswith("adaptarm: compiling the closed loop")
    assert Path(where).is_relative_to(nb)
    (generated,) = (tmp_path / "c" / "loops").glob("adaptarm_loop_*.py")
    Path(where).mkdir(parents=True, exist_ok=True)
    (Path(where) / f"{generated.stem}.sample_loop-169.py311.nbi").write_bytes(b"")
    assert _loop_module_run(tmp_path / "c", nb) == (where, "")


def _regressor_run(cache: Path) -> str:
    """stderr of a process that evaluates the two-link arm's regressor over a short series
    (what the drift monitor does after a run)."""
    code = (
        "import numpy as np\n"
        "from adaptarm.analysis.excitation import regressor_history\n"
        "from adaptarm.models import TwoLinkPlanar\n"
        "z = np.zeros((3, 2))\n"
        "regressor_history(TwoLinkPlanar.paper(), z, z, z, z)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), ADAPTARM_CACHE_DIR=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stderr


def test_the_regressor_over_a_run_announces_itself_with_its_own_compile_time(tmp_path):
    """The regressor over a run (a function of the controller step's module) says that it
    compiles as itself, with its own estimate, not as the loop with the loop's 5 to 30 s; its
    compile time is kept under its own name and quoted next time; with a cache it is silent."""
    from adaptarm.jit import binding

    first = _regressor_run(tmp_path)
    assert first == (
        "adaptarm: compiling the regressor over the run for adaptarm.models.kernels_two_link "
        f"(first run with these sources: {binding.FIRST_FUNCTION_COMPILE}; cached in "
        f"{tmp_path / 'loops'})\n"
    )
    times = json.loads((tmp_path / "loops" / "compile-seconds.json").read_text())
    key = "adaptarm_step_adaptarm_models_kernels_two_link.regressor_grid"
    assert list(times) == [key] and 0 < times[key] < 60
    assert _regressor_run(tmp_path) == ""  # loaded from Numba's cache
    # a new machine's cache without the compiled function, with a record of 3.2 s
    for f in (tmp_path / "loops" / "__pycache__").glob("*regressor_grid*"):
        f.unlink()
    (tmp_path / "loops" / "compile-seconds.json").write_text(json.dumps({key: 3.2}))
    assert "(first run with these sources: the last compile of it here took 3 s;" in (
        _regressor_run(tmp_path)
    )


def test_a_function_that_compiled_in_under_a_second_here_compiles_without_a_word(
    tmp_path, monkeypatch, capsys
):
    from types import SimpleNamespace

    from adaptarm.jit import binding

    monkeypatch.setenv("ADAPTARM_CACHE_DIR", str(tmp_path))
    binding.cache_dir().mkdir(parents=True)
    mod = SimpleNamespace(
        __name__="adaptarm_step_adaptarm_models_kernels_two_link_0123456789abcdef"
    )
    binding._record_compile(mod.__name__ + ".regressor_grid", 0.4)
    binding._announce_function(mod, "regressor_grid", "the regressor over the run", "x")
    binding._announce_function(mod, "other", "another function", "x")
    assert capsys.readouterr().err == (
        "adaptarm: compiling another function for x (first run with these sources: "
        f"{binding.FIRST_FUNCTION_COMPILE}; cached in {binding.cache_dir()})\n"
    )
