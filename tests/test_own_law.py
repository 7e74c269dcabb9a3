"""A user's own law (the Law interface): the example file through every engine, its equations
against a NumPy oracle and an independent continuous-time solve, and one-line errors for a
broken law file."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import adaptarm
from adaptarm import cli
from adaptarm.control.law import law_class
from adaptarm.models import get_model
from adaptarm.signals import Reference

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
LAW_FILE = EXAMPLES / "laws" / "normalized.py"
LAW_TOML = EXAMPLES / "laws" / "normalized.toml"
P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]


def _law():
    return law_class(f"{LAW_FILE}:NormalizedGradient")


def _oracle(model, q, qd, q_d, qd_d, qdd_d, z, P_hat, *, lam, K, Ki, Gamma, nu, A_hat_inv):
    """The example's equations written plainly: Eqs. (1)-(3) with H(s) = 1/(s + lam), tau of
    Eqs. (17)-(18), z' = r and P_hat' = Gamma Psi^T r / (1 + nu ||Psi||_F^2)."""
    e, ed = q_d - q, qd_d - qd
    r = ed + lam * e
    Psi = model.regressor(q, qd, qd_d + lam * e, qdd_d + lam * ed)
    tau = A_hat_inv * (Psi @ P_hat + K @ r + Ki @ z)
    dP = Gamma @ Psi.T @ r / (1.0 + nu * np.sum(Psi * Psi))
    return tau, r, dP


def test_the_example_law_is_its_equations():
    model = get_model("two-link-paper")
    rng = np.random.default_rng(3)
    K = np.array([[20.0, 1.0], [1.0, 15.0]])
    Ki = np.diag([40.0, 30.0])
    Gamma = np.diag(rng.uniform(0.5, 4.0, 8))
    law = _law()(model, A_hat=[0.8, 1.3], K=K, Ki=Ki, gamma=np.diag(Gamma), nu=0.3, P_hat0=P_HAT0)
    for _ in range(20):
        q, qd, q_d, qd_d, qdd_d, z = rng.normal(size=(6, 2))
        x = law.initial_state()
        x[:2] = z
        x[2:10] = rng.normal(size=8)
        tau, dx = law.evaluate(0.0, q, qd, Reference(q_d, qd_d, qdd_d), x)
        tau_o, r_o, dP_o = _oracle(
            model,
            q,
            qd,
            q_d,
            qd_d,
            qdd_d,
            z,
            x[2:10],
            lam=5.0,
            K=K,
            Ki=Ki,
            Gamma=Gamma,
            nu=0.3,
            A_hat_inv=1.0 / np.array([0.8, 1.3]),
        )
        np.testing.assert_allclose(tau, tau_o, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(dx[:2], r_o, rtol=0, atol=1e-14)
        np.testing.assert_allclose(dx[2:10], dP_o, rtol=1e-13, atol=1e-14)


def test_nu_zero_is_the_papers_gradient_law():
    model = get_model("two-link-paper")
    from adaptarm.control import AdaptiveController

    own = _law()(model, K=20.0, Ki=40.0, gamma=0.5, nu=0.0, P_hat0=P_HAT0)
    paper = AdaptiveController(model, K=20.0, Ki=40.0, Gamma=0.5, P_hat0=P_HAT0)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, qd, q_d, qd_d, qdd_d = rng.normal(size=(5, 2))
        ref = Reference(q_d, qd_d, qdd_d)
        x = paper.initial_state() + rng.normal(size=paper.n_states)
        a, b = own.evaluate(0.0, q, qd, ref, x), paper.evaluate(0.0, q, qd, ref, x)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-13, atol=1e-13)


def _continuous_scenario():
    scn = adaptarm.load_scenario(LAW_TOML).to_dict()
    sim = {
        k: v
        for k, v in scn["simulation"].items()
        if k not in ("rate_hz", "substeps", "engine", "integrator")
    }
    scn["simulation"] = {
        **sim,
        "mode": "continuous",
        "rtol": 1e-10,
        "atol": 1e-12,
        "duration": 2.0,
        "output_dt": 0.01,
    }
    return scn


def test_the_example_matches_an_independent_continuous_solve():
    """nu = 0.3, gamma = 4 on the paper's arm: adaptarm's continuous engine against the closed
    loop written here in NumPy (the model's D, C, G and the law's equations), solve_ivp."""
    scn = _continuous_scenario()
    res = adaptarm.simulate(scn)
    model = get_model("two-link-paper")
    A = np.array([0.6, 0.6])
    traj = adaptarm.scenario.build_trajectory(adaptarm.load_scenario(scn)["trajectory"])
    K, Ki, Gamma = 20.0 * np.eye(2), 40.0 * np.eye(2), 4.0 * np.eye(8)

    def rhs(t, y):
        q, qd, z, P_hat = y[:2], y[2:4], y[4:6], y[6:]
        q_d, qd_d, qdd_d = traj(t)
        tau, r, dP = _oracle(
            model,
            q,
            qd,
            q_d,
            qd_d,
            qdd_d,
            z,
            P_hat,
            lam=5.0,
            K=K,
            Ki=Ki,
            Gamma=Gamma,
            nu=0.3,
            A_hat_inv=np.ones(2),
        )
        qdd = np.linalg.solve(
            model.mass_matrix(q), A * tau - model.coriolis_matrix(q, qd) @ qd - model.gravity(q)
        )
        return np.concatenate([qd, qdd, r, dP])

    y0 = np.concatenate([np.zeros(4), np.zeros(2), P_HAT0])
    sol = solve_ivp(rhs, (0.0, 2.0), y0, method="DOP853", t_eval=res.t, rtol=1e-11, atol=1e-13)
    assert sol.success
    np.testing.assert_allclose(res.q, sol.y[:2].T, rtol=0, atol=1e-7)
    np.testing.assert_allclose(res.P_hat, sol.y[6:].T, rtol=0, atol=1e-7)
    assert np.abs(res.P_hat[-1] - res.P_hat[0]).max() > 0.05  # it adapted


@pytest.mark.slow
def test_the_law_file_runs_alike_in_the_sampled_engines_and_the_real_time_step():
    scn = adaptarm.load_scenario(LAW_TOML).updated({"simulation.duration": 1.0})
    rc = adaptarm.simulate(scn)
    rp = adaptarm.simulate(scn.updated({"simulation.engine": "python"}))
    assert (rc.solver["engine"], rp.solver["engine"]) == ("compiled", "python")
    np.testing.assert_allclose(rc.q, rp.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rc.P_hat, rp.P_hat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rc.tau, rp.tau, rtol=0, atol=1e-10)
    # the real-time controller fed the run's measurements commands the run's torques
    from adaptarm import realtime

    for compiled in (True, False):
        ctl = realtime.Controller.from_scenario(scn)
        assert ctl._fast is not None
        if not compiled:
            ctl._fast = None  # the Python step: the law's evaluate
        taus = [
            ctl.step(t, q, qd) for t, q, qd in zip(rc.t[:200], rc.q[:200], rc.qd[:200], strict=True)
        ]
        np.testing.assert_allclose(np.array(taus), rc.tau[:200], rtol=0, atol=1e-9)


@pytest.mark.slow
def test_the_law_file_runs_in_batch_sweep_and_compare(tmp_path):
    from adaptarm.batch import run_batch

    base = adaptarm.load_scenario(LAW_TOML).updated({"simulation.duration": 0.5})
    scns = [base.updated({"controller.nu": nu}) for nu in (0.0, 0.3, 3.0)]
    rows = run_batch(scns, parallel=False)
    assert [r["engine"] for r in rows] == ["compiled"] * 3
    for scn, row in zip(scns, rows, strict=True):
        m = adaptarm.simulate(scn).metrics()
        assert row["rms_error_1"] == pytest.approx(m["rms_error"][0], rel=1e-12)
    assert rows[0]["rms_error_1"] != rows[2]["rms_error_1"]
    # a sweep over nu on two worker processes (which import the law file themselves)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        textwrap.dedent(f"""
        base = "{LAW_TOML}"
        runs = 4
        chunk_size = 2
        [set]
        "simulation.duration" = 0.3
        [vary]
        "controller.nu" = {{ uniform = [0.0, 2.0] }}
    """)
    )
    assert (
        cli.main(
            [
                "sweep",
                str(sweep),
                "--out",
                str(tmp_path / "s"),
                "--workers",
                "2",
                "--no-plots",
                "--no-progress",
            ]
        )
        == 0
    )
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "s" / "runs.parquet")
    assert table.num_rows == 4 and set(table["status"].to_pylist()) == {"ok"}
    # compare: the law file against the paper's law, named relative to the suite file
    shutil.copy(LAW_FILE, tmp_path / "mine.py")
    suite = tmp_path / "suite.toml"
    suite.write_text(
        textwrap.dedent("""
        name = "own-law"
        [laws.adaptive]
        K = 20.0
        Ki = 40.0
        gamma = 0.5
        initial_parameter_scale = 0.5
        [laws.normalized]
        law = "mine.py:NormalizedGradient"
        K = 20.0
        Ki = 40.0
        gamma = 4.0
        nu = 0.3
        [robots.paper]
        robot = { model = "two-link-paper" }
        plant = { input_scaling = [0.6, 0.6] }
        trajectory = { kind = "cubic", q0 = [0.0, 0.0], qf = [0.5, 1.0], tf = 0.5 }
        simulation = { mode = "sampled", duration = 0.6, rate_hz = 1000.0, output_dt = 0.01 }
        [conditions.nominal]
    """)
    )
    assert (
        cli.main(
            [
                "compare",
                str(suite),
                "--out",
                str(tmp_path / "c"),
                "--workers",
                "1",
                "--no-progress",
                "--no-plots",
            ]
        )
        == 0
    )
    import json

    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert {r["law"] for r in summary["ranking"]} == {"adaptive", "normalized"}


def test_a_copied_law_file_runs_from_a_users_own_folder(tmp_path, capsys):
    mine = tmp_path / "my_project"
    mine.mkdir()
    shutil.copy(LAW_FILE, mine / "normalized.py")
    text = LAW_TOML.read_text().replace("duration = 5.0", "duration = 0.2")
    (mine / "arm.toml").write_text(
        text.replace('mode = "sampled"', 'mode = "sampled"\nengine = "python"')
    )
    assert (
        cli.main(["run", str(mine / "arm.toml"), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    )
    import json

    origin = f"{mine / 'normalized.py'}:NormalizedGradient"
    scenario = json.loads((tmp_path / "out" / "scenario.json").read_text())
    assert scenario["controller"]["law"] == origin
    run = json.loads((tmp_path / "out" / "run.json").read_text())
    assert run["controller"]["law"] == "normalized" and run["controller"]["law_class"] == origin


def test_the_law_class_itself_in_python():
    cls = _law()
    scn = adaptarm.load_scenario(LAW_TOML).to_dict()
    scn["controller"]["law"] = cls
    scn["simulation"].update(duration=0.1, engine="python")
    res = adaptarm.simulate(scn)
    assert res.controller["law"] == "normalized"
    from adaptarm import realtime

    model = get_model("two-link-paper")
    traj = adaptarm.scenario.build_trajectory(adaptarm.load_scenario(scn)["trajectory"])
    ctl = realtime.Controller.from_law(
        cls, traj, model=model, K=20.0, Ki=40.0, gamma=4.0, nu=0.3, P_hat0=P_HAT0
    )
    tau = ctl.step(0.0, np.zeros(2), np.zeros(2))
    assert np.isfinite(tau).all()


_GOOD = LAW_FILE.read_text()
_BROKEN = {
    "syntax": (_GOOD.replace("n, p = Psi.shape", "n, p = Psi.shape("), "syntax error at line"),
    "missing class": (
        _GOOD.replace("class NormalizedGradient", "class NormalisedGradient"),
        "has no class 'NormalizedGradient' (did you mean 'NormalisedGradient'?)",
    ),
    "not a law": (
        _GOOD.replace("class NormalizedGradient(Law)", "class NormalizedGradient"),
        "NormalizedGradient is not a subclass of adaptarm.control.Law",
    ),
    "unknown argument": (
        _GOOD.replace("def output_rate(Psi, r,", "def output_rate(Psi, rr,"),
        "output_rate takes 'rr', which adaptarm does not give",
    ),
    "cannot compile": (
        _GOOD.replace("norm2 = 0.0", "norm2 = {}"),
        "output_rate does not compile or run",
    ),
    "bad part": (
        _GOOD.replace('scratch = "p"', 'scratch = "p"\n    parts = {"S": "q"}'),
        "part 'S'",
    ),
    "bad initial size": (
        _GOOD.replace(
            'scratch = "p"',
            'scratch = "p"\n    parts = {"S": "n"}\n'
            "\n    def initial(self):\n"
            '        return {"S": [1.0, 2.0, 3.0]}',
        ),
        "part 'S' of law 'normalized' has shape (2,)",
    ),
    "index outside": (
        _GOOD.replace("tau[i] = C.A_hat_inv[i] * acc", "tau[i + 1] = acc"),
        "output_rate does not compile or run: index is out of bounds",
    ),
    "raises on load": (_GOOD + "\nraise RuntimeError('boom')\n", "RuntimeError while loading"),
}


@pytest.mark.parametrize("case", sorted(_BROKEN))
def test_a_broken_law_file_is_one_line_and_exit_2(tmp_path, capsys, case):
    text, message = _BROKEN[case]
    (tmp_path / "normalized.py").write_text(text)
    toml = LAW_TOML.read_text().replace("duration = 5.0", "duration = 0.1")
    (tmp_path / "arm.toml").write_text(
        toml.replace('mode = "sampled"', 'mode = "sampled"\nengine = "python"')
    )
    out = tmp_path / "out"
    assert cli.main(["run", str(tmp_path / "arm.toml"), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "edit, message",
    [
        ({"nu": -1.0}, "controller.nu: must not be negative"),
        ({"nuu": 1.0}, "controller.nuu: unknown key (did you mean 'nu'?)"),
        ({"K": [20.0, -1.0]}, "controller.K: must be positive definite"),
        ({"gamma": [1.0, 2.0]}, "controller.gamma: must have 8 entries"),
    ],
)
def test_a_law_files_keys_are_checked_like_the_built_in_ones(tmp_path, capsys, edit, message):
    scn = adaptarm.load_scenario(LAW_TOML).to_dict()
    scn["controller"].update(edit)
    with pytest.raises(adaptarm.ScenarioError) as err:
        adaptarm.load_scenario(scn)
    assert str(err.value) == message or str(err.value).startswith(message), str(err.value)


def test_a_missing_law_file_is_one_line(tmp_path, capsys):
    toml = LAW_TOML.read_text().replace("normalized.py:", "nowhere.py:")
    (tmp_path / "arm.toml").write_text(toml)
    assert cli.main(["run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "law file not found:" in err and "nowhere.py" in err and len(err.splitlines()) == 1


def test_a_law_file_that_is_a_named_pipe_never_blocks(tmp_path, capsys):
    import os

    os.mkfifo(tmp_path / "normalized.py")
    (tmp_path / "arm.toml").write_text(LAW_TOML.read_text())
    assert cli.main(["run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"adaptarm: error: law file is not a regular file (a named pipe): "
        f"{tmp_path / 'normalized.py'}"
    )


@pytest.mark.slow
def test_the_law_file_runs_on_a_urdf_robot_compiled_as_in_python():
    """The Panda from its URDF: the compiled loop (adaptarm's URDF kernels) and the Python
    sampled loop (Pinocchio's regressor and dynamics) agree on every field of the Result."""
    pytest.importorskip("pinocchio")
    sys.path.insert(0, str(Path(__file__).parent))
    from test_engines_agree import assert_results_agree

    scn = adaptarm.load_scenario(EXAMPLES / "panda.toml").to_dict()
    ctrl = scn["controller"]
    scn["controller"] = {
        "law": f"{LAW_FILE}:NormalizedGradient",
        "K": ctrl["K"],
        "Ki": 0.0,
        "gamma": 2.0,
        "nu": 0.3,
        "filter": ctrl["filter"],
        "initial_parameter_scale": ctrl["initial_parameter_scale"],
    }
    scn["simulation"] = {
        "mode": "sampled",
        "rate_hz": 1000.0,
        "duration": 0.3,
        "output_dt": 0.01,
        "substeps": 1,
    }
    rc = adaptarm.simulate(scn)
    scn["simulation"]["engine"] = "python"
    rp = adaptarm.simulate(scn)
    assert (rc.solver["engine"], rp.solver["engine"]) == ("compiled", "python")
    assert_results_agree(rc, rp)


def test_the_example_imports_nothing_private():
    src = LAW_FILE.read_text()
    imports = [ln.strip() for ln in src.splitlines() if ln.strip().startswith(("import ", "from "))]
    assert imports == ["from adaptarm.control import Key, Law"]
    # and it runs when loaded in a process that has never seen it
    code = (
        f"import adaptarm; s = adaptarm.load_scenario({str(LAW_TOML)!r}); "
        "print(s['controller']['law'])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("normalized.py:NormalizedGradient")
