"""Command line and scenario validation: outputs, and one-line errors with exit status 2."""

import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.paper import paper_scenario_path

PAPER_TOML = paper_scenario_path().read_text()


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _run_cli(capsys, *argv):
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_run_writes_metrics_timeseries_and_figures(tmp_path, capsys):
    scn = _write(tmp_path, PAPER_TOML.replace("duration = 5.0", "duration = 1.5"))
    out = tmp_path / "out"
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(out))
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_error", "max_abs_error", "final_error", "final_parameters", "max_abs_torque"):
        assert key in m
    assert len(m["rms_error"]) == 2 and len(m["final_parameters"]) == 8
    assert set(m["lyapunov"]) >= {"V0", "V_final", "max_increase"}
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:8] == ["t", "q_1", "qd_1", "q_d_1", "qd_d_1", "e_1", "r_1", "tau_1"]
    assert header[15:24] == [f"P_hat_{j}" for j in range(1, 9)] + ["V"]
    assert header[24:] == (
        ["z_1", "z_2", "a_1", "a_2"]
        + [f"P_true_{j}" for j in range(1, 9)]
        + [f"P_target_{j}" for j in range(1, 9)]
    )
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert data.shape == (1501, 1 + 7 * 2 + 8 + 1 + 2 * 2 + 2 * 8)
    assert (
        m["changes"] == []
        and "Before and after each change" not in (out / "report.html").read_text()
    )
    assert (out / "position.png").stat().st_size > 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


def test_paper_command_writes_study(tmp_path, capsys):
    out = tmp_path / "paper"
    code, stdout, err = _run_cli(capsys, "paper", "--out", str(out), "--duration", "2")
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["runs"]) == {"adaptive", "non_adaptive"}
    for k in range(1, 8):
        assert len(list(out.glob(f"fig{k}_*.png"))) == 1
    assert (out / "lyapunov.png").exists()
    report = (out / "report.md").read_text()
    assert "K = diag(" in report and "fig7_parameters_adaptive.png" in report
    assert gc.get_freeze_count() == 0  # the command's caller gets its collector back


BAD = [
    (
        '[controller]\nlaw = "adaptive"\nK = [20.0, 20.0]\ngama = 0.5\n',
        "controller.gama: unknown key (did you mean 'gamma'?)",
    ),
    ('[controller]\nlaw = "adaptive"\n', "controller.K: missing required key"),
    (
        "[plant]\ninput_scaling = [0.6]\n[controller]\nK = [1.0, 1.0]\n",
        "plant.input_scaling: must have 2 entries",
    ),
    ("[controller]\nK = [20.0, -1.0]\n", "controller.K: must be positive definite"),
    (
        "[controller]\nK = [20.0, 20.0]\nKi = [-1.0, 0.0]\n",
        "controller.Ki: must be positive semidefinite",
    ),
    (
        "[controller]\nK = [20.0, 20.0]\ngamma = 0.0\n",
        "controller.gamma: must be positive definite",
    ),
    (
        "[plant]\ninput_scaling = [0.6, 0.0]\n[controller]\nK = [1.0, 1.0]\n",
        "plant.input_scaling[1]: must be positive",
    ),
    ("[controller]\nK = [20.0, nan]\n", "controller.K[1]: must be finite"),
    ('[controller]\nK = [20.0, 20.0]\nlaw = "magic"\n', "controller.law: must be one of"),
    ('[robot]\nmodel = "nope"\n', "robot.model: unknown robot model 'nope'"),
    (
        "[controller]\nK = [20.0, 20.0]\n"
        "filter = { num = [[1.0], [1.0]], den = [[1.0, 2.0, 1.0], [1.0, 2.0]] }\n",
        "relative degree 1",
    ),
    (
        "[controller]\nK = [20.0, 20.0]\nfilter = { lambda = -1.0 }\n",
        "controller.filter.lambda: must be positive",
    ),
    (
        "[controller]\nK = [20.0, 20.0]\n[simulation]\nduration = 0\n",
        "simulation.duration: must be positive",
    ),
    (
        "[controller]\nK = [20.0, 20.0]\ninput_scaling_estimate = [1.0, -1.0]\n",
        "input_scaling_estimate[1]: must be positive",
    ),
    ("[controler]\n", "controler: unknown section (did you mean 'controller'?)"),
    ("this is = = not toml", "is not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_scenarios_get_one_line_error_and_exit_2(tmp_path, capsys, text, message):
    base = '[trajectory]\nkind = "cubic"\nqf = [1.0, 2.0]\ntf = 1.0\n'
    needs_base = "[trajectory]" not in text and "toml" not in message
    scn = _write(tmp_path, text + ("\n" + base if needs_base else ""))
    out = tmp_path / "out"
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("adaptarm: error: ")
    assert message in lines[0]
    assert not out.exists()


def test_missing_scenario_file(tmp_path, capsys):
    code, _, err = _run_cli(
        capsys, "run", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")
    )
    assert code == 2 and "scenario file not found" in err


def test_unwritable_out_path(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    scn = _write(tmp_path, PAPER_TOML.replace("duration = 5.0", "duration = 0.2"))
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(blocker / "sub"))
    assert code == 2 and "--out" in err and len(err.strip().splitlines()) == 1
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(blocker))
    assert code == 2 and "not a folder" in err


def test_failed_run_leaves_existing_output_untouched(tmp_path, capsys, monkeypatch):
    scn = _write(tmp_path, PAPER_TOML.replace("duration = 5.0", "duration = 0.2"))
    out = tmp_path / "out"
    assert main(["run", str(scn), "--out", str(out), "--no-plots"]) == 0  # an earlier output
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    import errno

    import adaptarm.commands._outputs as outputs

    def boom(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs, "write_csv", boom)
    capsys.readouterr()
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(out), "--no-plots")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "No space left" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]


def test_out_never_replaces_a_folder_that_is_not_adaptarm_output(tmp_path, capsys, monkeypatch):
    proj = tmp_path / "proj"
    proj.mkdir()
    scn = _write(proj, PAPER_TOML.replace("duration = 5.0", "duration = 0.2"), name="scn.toml")
    (proj / "notes.txt").write_text("mine")
    code, _, err = _run_cli(capsys, "run", str(scn), "--out", str(proj))
    assert code == 2 and "not adaptarm output" in err
    assert sorted(p.name for p in proj.iterdir()) == ["notes.txt", "scn.toml"]
    monkeypatch.chdir(proj)
    for bad in (".", "", str(tmp_path)):
        code, _, err = _run_cli(capsys, "run", "scn.toml", "--out", bad)
        assert code == 2 and len(err.strip().splitlines()) == 1, (bad, err)
    # an earlier output is replaced by the next run
    code, _, _ = _run_cli(capsys, "run", "scn.toml", "--out", "o", "--no-plots")
    code2, _, _ = _run_cli(capsys, "run", "scn.toml", "--out", "o", "--no-plots")
    assert code == code2 == 0
    assert (proj / "o" / "scenario.json").exists() and (proj / "o" / "run.json").exists()
    assert sorted(p.name for p in proj.iterdir()) == ["notes.txt", "o", "scn.toml"]


def test_subprocess_exit_status_and_no_traceback(tmp_path):
    scn = _write(tmp_path, "[controller]\nK = [20.0, 20.0]\nKi = 'x'\n")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1] / "src"))
    proc = subprocess.run(
        [sys.executable, "-m", "adaptarm", "run", str(scn), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "adaptarm: error: controller.Ki: must be a number, got 'x'"


def test_the_command_line_entry_freezes_its_objects_only_as_it_ends(tmp_path):
    """``adaptarm`` (``adaptarm.cli:console``, as ``python -m adaptarm``) returns the
    command's status with every object it loaded frozen out of the collector (no last scan
    at exit), its output written; :func:`adaptarm.cli.main` called from Python leaves the
    caller's collector as it was."""
    import tomllib

    scripts = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert scripts["project"]["scripts"] == {"adaptarm": "adaptarm.cli:console"}
    code = (
        "import gc, json, sys\n"
        "from adaptarm.cli import console, main\n"
        "short = ['--set', 'simulation.duration=0.2', '--no-plots', '--quiet']\n"
        "a = main(['run', sys.argv[1], '--out', sys.argv[2] + '-a', *short])\n"
        "thawed = gc.get_freeze_count()\n"
        "b = console(['run', sys.argv[1], '--out', sys.argv[2], *short])\n"
        "bad = console(['run', sys.argv[1] + '.missing', '--out', sys.argv[2] + '-x'])\n"
        "print(json.dumps([a, thawed, b, bad, gc.get_freeze_count(), gc.isenabled()]))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1] / "src"))
    proc = subprocess.run(
        [sys.executable, "-c", code, str(paper_scenario_path()), str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    a, thawed, b, bad, frozen, enabled = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (a, thawed, b, bad) == (0, 0, 0, 2)
    assert frozen > 10_000 and enabled  # (the collector still runs for what comes later)
    assert (tmp_path / "o" / "metrics.json").is_file()
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())


def test_version_is_the_packages_one_version(capsys):
    """``adaptarm --version`` prints adaptarm/_version.py's version, which pyproject takes as
    its own (``dynamic``), so the wheel, the package and the command line cannot disagree."""
    import tomllib
    from pathlib import Path

    import adaptarm
    from adaptarm.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"adaptarm {adaptarm.__version__}"
    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert (
        project["tool"]["setuptools"]["dynamic"]["version"]["attr"]
        == "adaptarm._version.__version__"
    )
