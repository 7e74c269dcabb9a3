"""Optional extras: a feature whose extra is missing gives one line naming the extra, exit 2;
the core (two-link studies) runs with every extra missing.

A missing package is simulated in a fresh interpreter with ``sys.modules[name] = None``, which
makes ``import name`` raise ModuleNotFoundError exactly as on an install without it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
EXTRA_MODULES = {"urdf": ["pinocchio"], "mujoco": ["mujoco"], "dask": ["dask", "distributed"]}


def _cli(argv, missing, cwd):
    """Run ``adaptarm ARGV`` in a fresh interpreter where the modules ``missing`` cannot import."""
    code = (
        "import sys\n"
        f"for m in {list(missing)!r}: sys.modules[m] = None\n"
        "from adaptarm.cli import main\n"
        f"sys.exit(main({list(map(str, argv))!r}))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def _one_line(proc, needle):
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr == f"adaptarm: error: {needle}\n"


def test_builtin_urdf_robot_without_urdf_extra(tmp_path):
    proc = _cli(
        ["run", EXAMPLES / "panda.toml", "--out", tmp_path / "out"], ["pinocchio"], tmp_path
    )
    _one_line(proc, "robot 'panda' needs the urdf extra: pip install \"adaptarm[urdf]\"")
    assert not (tmp_path / "out").exists()


def test_urdf_file_scenario_without_urdf_extra(tmp_path):
    from adaptarm.models.robots import urdf_path

    toml = tmp_path / "s.toml"
    toml.write_text(f'[robot]\nurdf = "{urdf_path("double-pendulum")}"\n')
    proc = _cli(["run", toml, "--out", tmp_path / "out"], ["pinocchio"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("adaptarm: error: URDF robot ")
    assert proc.stderr.endswith('needs the urdf extra: pip install "adaptarm[urdf]"\n')
    assert proc.stderr.count("\n") == 1


def test_mujoco_engine_without_mujoco_extra(tmp_path):
    proc = _cli(
        ["run", EXAMPLES / "paper-mujoco.toml", "--out", tmp_path / "out"], ["mujoco"], tmp_path
    )
    _one_line(
        proc, "plant engine 'mujoco' needs the mujoco extra: pip install \"adaptarm[mujoco]\""
    )
    assert not (tmp_path / "out").exists()


def test_dask_backend_without_dask_extra(tmp_path):
    proc = _cli(
        [
            "sweep",
            EXAMPLES / "sweeps" / "paper.toml",
            "--out",
            tmp_path / "out",
            "--backend",
            "dask",
            "--scheduler",
            "tcp://127.0.0.1:1",
        ],
        ["dask", "distributed"],
        tmp_path,
    )
    _one_line(proc, '--backend dask needs the dask extra: pip install "adaptarm[dask]"')


def test_core_runs_without_any_extra(tmp_path):
    """The two-link study and the robot list need no extra (what the core install holds)."""
    missing = [m for mods in EXTRA_MODULES.values() for m in mods]
    toml = tmp_path / "short.toml"
    toml.write_text(
        (EXAMPLES / "paper.toml").read_text().replace("duration = 5.0", "duration = 0.2")
    )
    assert "duration = 0.2" in toml.read_text()
    proc = _cli(["run", toml, "--out", tmp_path / "out", "--no-plots"], missing, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "metrics.json").exists()
    proc = _cli(["robots"], missing, tmp_path)
    assert proc.returncode == 0 and "panda" in proc.stdout, proc.stderr


def test_require_passes_other_import_errors(monkeypatch, tmp_path):
    """Only the named module's absence is a missing extra; a module that is there but fails to
    import one of its own dependencies is a broken install and propagates as it is."""
    from adaptarm._extras import MissingExtraError, require

    assert require("json", "urdf", "x").dumps(1) == "1"
    monkeypatch.setitem(sys.modules, "pinocchio", None)
    with pytest.raises(MissingExtraError, match=r"^robot 'x' needs the urdf extra"):
        require("pinocchio", "urdf", "robot 'x'")
    (tmp_path / "adaptarm_broken_extra.py").write_text("import adaptarm_no_such_dependency\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="adaptarm_no_such_dependency"):
        require("adaptarm_broken_extra", "urdf", "x")
