"""Sweeps: reproducible draws, identical tables whatever the workers or backend, resume after
an interruption, one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from adaptarm import cli
from adaptarm.backends import DaskBackend, LocalBackend
from adaptarm.errors import ScenarioError
from adaptarm.io import OutputError
from adaptarm.sweep import draw_inputs, load_sweep, run_sweep

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _identical(a, b) -> bool:
    """Same schema and the same bits in every cell (NaN included)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x = a[name].to_numpy(zero_copy_only=False)
        y = b[name].to_numpy(zero_copy_only=False)
        if x.dtype.kind == "f":
            if not np.array_equal(x.view(np.int64), y.view(np.int64)):
                return False
        elif x.tolist() != y.tolist():
            return False
    return True


def _spec_dict(runs=40, duration=0.4, chunk_size=10, **vary):
    base = {
        "plant": {"input_scaling": [0.6, 0.6]},
        "controller": {
            "K": [20.0, 20.0],
            "Ki": [5.0, 5.0],
            "gamma": 0.5,
            "initial_parameters": [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6],
        },
        "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
        "simulation": {"mode": "sampled", "duration": duration, "substeps": 1},
    }
    vary = vary or {
        "plant.input_scaling": {"uniform": [0.3, 1.5]},
        "controller.initial_parameters": {"scale_uniform": [0.5, 1.5]},
        "controller.gamma": {"loguniform": [0.1, 10.0]},
        "controller.K": {"grid": [[10.0, 10.0], [20.0, 20.0]]},
    }
    return {"scenario": base, "runs": runs, "seed": 7, "chunk_size": chunk_size, "vary": vary}


def test_draws_follow_their_distributions_and_depend_only_on_run_index():
    spec = load_sweep(_spec_dict(runs=2000))
    draws = [draw_inputs(spec, i)[1] for i in range(2000)]
    A = np.array([d["plant.input_scaling"] for d in draws])
    assert A.shape == (2000, 2) and A.min() >= 0.3 and A.max() < 1.5
    assert abs(A.mean() - 0.9) < 0.02  # uniform mean, 2000 x 2 draws: std of mean 0.0055
    g = np.log([d["controller.gamma"] for d in draws])
    assert abs(g.mean() - 0.5 * (np.log(0.1) + np.log(10.0))) < 0.1
    ratio = np.array([d["controller.initial_parameters"] for d in draws]) / np.array(
        spec.base["controller"]["initial_parameters"]
    )
    assert ratio.min() >= 0.5 and ratio.max() < 1.5
    assert [d["controller.K"] for d in draws[:4]] == [[10.0, 10.0], [20.0, 20.0]] * 2
    # run i's inputs come from its own stream: the same whatever else is drawn
    spec2 = load_sweep(_spec_dict(runs=5))
    assert draw_inputs(spec2, 3) == draw_inputs(spec, 3)
    assert draw_inputs(spec, 3) != draw_inputs(spec, 4)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"runz": 3}, r"sweep.runz: unknown key \(did you mean 'runs'\?\)"),
        ({"vary": {"plant.input_scaling": {"uniformm": [0, 1]}}}, "did you mean 'uniform'"),
        ({"vary": {"plant.gain": {"uniform": [0, 1]}}}, "no key 'plant.gain'"),
        ({"vary": {"controller.gamma": {"loguniform": [0.0, 1.0]}}}, "must be positive"),
        ({"vary": {"controller.gamma": {"uniform": [2.0, 1.0]}}}, "exceeds upper bound"),
        ({"vary": {"controller.K": {"grid": [[1.0, 1.0], [2.0]]}}}, "same shape"),
        ({"vary": {"controller.gamma": {"uniform": [-2.0, -1.0]}}}, "controller.gamma"),
        ({"runs": 0}, "sweep.runs: must be positive"),
    ],
)
def test_bad_sweep_files_give_one_line_errors(change, match):
    with pytest.raises(ScenarioError, match=match) as info:
        load_sweep({**_spec_dict(), **change})
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_same_table_whatever_the_workers_and_resume(tmp_path):
    """1 worker and 2 worker processes write identical tables; --resume after a lost chunk
    reruns only that chunk and gives the same table again; failed runs are rows, not crashes."""
    d = _spec_dict(runs=40)
    d["vary"]["controller.K"] = {"grid": [[10.0, 10.0], [20.0, 20.0], [-1.0, 5.0], [15.0, 15.0]]}
    spec = load_sweep(d)
    r1 = run_sweep(spec, tmp_path / "w1", backend=LocalBackend(1), progress=False, plots=False)
    r2 = run_sweep(spec, tmp_path / "w2", backend=LocalBackend(2), progress=False)
    t1 = pq.read_table(tmp_path / "w1" / "runs.parquet")
    t2 = pq.read_table(tmp_path / "w2" / "runs.parquet")
    assert _identical(t1, t2)
    assert t1.num_rows == 40 and t1["run"].to_pylist() == list(range(40))
    status = t1["status"].to_pylist()
    assert r1.failed == r2.failed == 10
    assert all(s.startswith("error: controller") for s in status[2::4])
    assert np.isnan(t1["rms_error_1"].to_numpy()[2::4]).all()
    assert set(t1["engine"].to_pylist()[:2]) == {"compiled"}
    summary = json.loads((tmp_path / "w2" / "summary.json").read_text())
    assert summary["ok"] == 30 and summary["failed"] == 10
    assert {p.name for p in (tmp_path / "w2" / "plots").iterdir()} == {
        "final_error_vs_inputs.png",
        "distributions.png",
        "worst_runs.png",
    }

    chunk = tmp_path / "w1" / "chunks" / "runs-0000010-0000020.parquet"
    chunk.unlink()
    with pytest.raises(OutputError, match="--resume"):
        run_sweep(spec, tmp_path / "w1", backend=LocalBackend(1), progress=False, plots=False)
    r3 = run_sweep(
        spec, tmp_path / "w1", backend=LocalBackend(1), resume=True, progress=False, plots=False
    )
    assert (r3.ran, r3.reused) == (10, 30)
    assert _identical(pq.read_table(tmp_path / "w1" / "runs.parquet"), t1)
    other = load_sweep({**d, "seed": 8})
    with pytest.raises(OutputError, match="different sweep"):
        run_sweep(other, tmp_path / "w1", resume=True, progress=False, plots=False)


def test_dask_cluster_gives_the_local_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = load_sweep(_spec_dict(runs=30))
    run_sweep(spec, tmp_path / "local", backend=LocalBackend(1), progress=False, plots=False)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        run_sweep(
            spec,
            tmp_path / "dask",
            backend=DaskBackend(cluster.scheduler_address),
            progress=False,
            plots=False,
        )
    assert _identical(
        pq.read_table(tmp_path / "dask" / "runs.parquet"),
        pq.read_table(tmp_path / "local" / "runs.parquet"),
    )


def test_example_sweep_file_and_fixed_settings():
    spec = load_sweep(EXAMPLES / "sweeps" / "paper.toml")
    assert spec.runs == 10000 and spec.base["simulation"]["mode"] == "sampled"
    assert spec.base["plant"]["input_scaling"] == [0.6, 0.6]  # from examples/paper.toml
    assert len(spec.input_columns) == 2 + 8 + 1 + 2
    with pytest.raises(ScenarioError, match="sweep base scenario: simulation.mode"):
        load_sweep({**_spec_dict(), "set": {"simulation.mode": "fast"}})


def test_cli_errors_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMANDS", ["sweep"])
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "missing.toml"\nruns = 3\n')
    assert cli.main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("adaptarm: error: scenario file not found") and "\n" not in err
    good = tmp_path / "good.toml"
    good.write_text(
        f'base = "{EXAMPLES / "paper.toml"}"\nruns = 2\n[set]\n"simulation.mode" = "sampled"\n'
    )
    assert cli.main(["sweep", str(good), "--out", str(tmp_path / "o"), "--backend", "dask"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "sweep",
                str(good),
                "--out",
                str(tmp_path / "o"),
                "--backend",
                "dask",
                "--scheduler",
                "tcp://127.0.0.1:9",
                "--connect-timeout",
                "1",
            ]
        )
        == 2
    )
    assert "cannot connect" in capsys.readouterr().err


def _good_sweep(tmp_path: Path) -> Path:
    good = tmp_path / "good.toml"
    good.write_text(
        f'base = "{EXAMPLES / "paper.toml"}"\nruns = 2\n[set]\n"simulation.mode" = "sampled"\n'
    )
    return good


def test_dask_scheduler_that_never_answers_or_has_no_worker_ends_in_the_timeout(
    tmp_path, dask_waits_end
):
    """A scheduler address that accepts and never answers, and a scheduler without workers:
    each one line and exit 2 within about --connect-timeout, and no output folder."""
    good = _good_sweep(tmp_path)
    dask_waits_end("sweep", good)


@pytest.mark.parametrize(
    "option,value,message",
    [
        ("--connect-timeout", "nan", "--connect-timeout must be a finite number of seconds > 0"),
        ("--connect-timeout", "inf", "--connect-timeout must be a finite number of seconds > 0"),
        ("--connect-timeout", "-1", "--connect-timeout must be a finite number of seconds > 0"),
        ("--connect-timeout", "0", "--connect-timeout must be a finite number of seconds > 0"),
        ("--scheduler", "tcp://127.0.0.1:99999", "the port must be in 1..65535, got 99999"),
        ("--scheduler", "tcp://127.0.0.1:0", "the port must be in 1..65535, got 0"),
        ("--scheduler", "127.0.0.1", "--scheduler must be a Dask scheduler address"),
        ("--scheduler", "tcp://127.0.0.1", "--scheduler must be a Dask scheduler address"),
    ],
)
def test_bad_connect_timeout_or_scheduler_address_is_one_line(
    tmp_path, capsys, monkeypatch, option, value, message
):
    pytest.importorskip("distributed")
    monkeypatch.setattr(cli, "COMMANDS", ["sweep"])
    args = {"--scheduler": "tcp://127.0.0.1:9", "--connect-timeout": "1", option: value}
    rc = cli.main(
        [
            "sweep",
            str(_good_sweep(tmp_path)),
            "--out",
            str(tmp_path / "o"),
            "--backend",
            "dask",
            *(x for kv in args.items() for x in kv),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("adaptarm: error: ")
    assert message in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_bad_connect_timeout_is_refused_with_the_local_backend_too(
    tmp_path, capsys, monkeypatch, value
):
    """A --connect-timeout that no backend could use is refused before any run, whichever
    backend is asked for."""
    monkeypatch.setattr(cli, "COMMANDS", ["sweep"])
    rc = cli.main(
        [
            "sweep",
            str(_good_sweep(tmp_path)),
            "--out",
            str(tmp_path / "o"),
            "--connect-timeout",
            value,
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert "--connect-timeout must be a finite number of seconds > 0" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_interrupted_sweep_keeps_chunks_and_resumes(tmp_path):
    """SIGINT in the middle of a sweep: exit 130, the chunks written so far stay, and --resume
    finishes to the same table as an uninterrupted sweep (2,000 runs: seconds between the first
    chunk and the last for the signal to arrive in)."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(
        f'base = "{EXAMPLES / "paper.toml"}"\nruns = 2000\nseed = 1\nchunk_size = 20\n'
        '[set]\n"simulation.mode" = "sampled"\n"simulation.substeps" = 1\n'
        '[vary]\n"plant.input_scaling" = { uniform = [0.3, 1.5] }\n'
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-c",
        "import sys; from adaptarm import cli; cli.COMMANDS = ['sweep'];"
        " sys.exit(cli.main(sys.argv[1:]))",
        "sweep",
        str(sweep),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-plots",
    ]
    # Ctrl-C as a terminal sends it: SIGINT unblocked and at its default in the child, whatever
    # the test process's thread inherited (a blocked or ignored SIGINT passes to a child)
    inherited = (signal.pthread_sigmask(signal.SIG_BLOCK, []), signal.getsignal(signal.SIGINT))

    def terminal_sigint():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=terminal_sigint
    )
    deadline = time.time() + 60
    while time.time() < deadline and not list((out / "chunks").glob("runs-*.parquet")):
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, f"{err.decode()[-2000:]} (test process: {inherited})"
    kept = list((out / "chunks").glob("runs-*.parquet"))
    assert 1 <= len(kept) < 100 and not (out / "runs.parquet").exists()
    assert subprocess.run(cmd + ["--resume", "--no-progress"], env=env).returncode == 0
    assert (
        subprocess.run(
            cmd[:4]
            + [
                str(sweep),
                "--out",
                str(tmp_path / "fresh"),
                "--workers",
                "1",
                "--no-plots",
                "--no-progress",
            ],
            env=env,
        ).returncode
        == 0
    )
    assert _identical(
        pq.read_table(out / "runs.parquet"), pq.read_table(tmp_path / "fresh" / "runs.parquet")
    )


def test_chunk_rows_equal_single_runs_through_simulate():
    """Each row of a chunk is, bit for bit, the metrics of its run simulated alone by
    adaptarm.simulate; a run whose draw is invalid (gamma drawn negative) has the one-line
    error of its scenario as status and NaN metrics."""
    import math

    import adaptarm
    from adaptarm.batch import flatten_metrics, metric_columns
    from adaptarm.scenario import load_scenario
    from adaptarm.sweep import run_chunk, run_scenario

    d = _spec_dict(runs=12, duration=0.3)
    d["vary"]["controller.gamma"] = {"normal": [0.6, 0.5]}
    spec = load_sweep(d)
    n, p = 2, 8
    draws = [draw_inputs(spec, i) for i in range(12)]
    res = run_chunk(
        dict(
            base=spec.base,
            seed_key=spec.seed_key,
            start=0,
            stop=12,
            seeds=[s for s, _ in draws],
            inputs=[i for _, i in draws],
            input_columns=spec.input_columns,
            vary=[(v.key, list(v.shape)) for v in spec.vary],
            n=n,
            p=p,
            law="adaptive",
        )
    )
    cols = res["columns"]
    failed = 0
    for r, (seed, inputs) in enumerate(draws):
        scn = run_scenario(spec, seed, inputs)
        try:
            load_scenario(scn)
        except ScenarioError as exc:
            failed += 1
            assert cols["status"][r] == f"error: {exc}" and "controller.gamma" in str(exc)
            assert all(math.isnan(cols[c][r]) for c in metric_columns(n, p))
            continue
        want = flatten_metrics(adaptarm.simulate(scn).metrics())
        assert cols["status"][r] == "ok" and cols["engine"][r] == "compiled"
        for c in metric_columns(n, p):
            got, exp = cols[c][r], want.get(c, math.nan)
            assert np.float64(got).view(np.int64) == np.float64(exp).view(np.int64), (r, c)
        assert cols["controller"][r] == want["controller"]
    assert 0 < failed < 12


class _Recording(LocalBackend):
    """A LocalBackend that records the name of each function it maps."""

    def __init__(self, workers):
        super().__init__(workers)
        self.mapped = []

    def map_unordered(self, fn, payloads):
        self.mapped.append(fn.__name__)
        return super().map_unordered(fn, payloads)


def test_worst_runs_are_rerun_by_the_sweeps_workers_as_they_run_here(tmp_path):
    """The worst runs' figure reruns its runs on the workers that ran the chunks (their compiled
    loop is loaded), and those Results are the ones this process gives, bit for bit; a sweep
    that ran nothing (all resumed) reruns them here; the figure is written either way."""
    from adaptarm.sweep import worst_results

    spec = load_sweep(_spec_dict(runs=40))
    backend = _Recording(2)
    run_sweep(spec, tmp_path / "s", backend=backend, progress=False)
    assert backend.mapped == ["run_chunk", "rerun"]
    assert (tmp_path / "s" / "plots" / "worst_runs.png").stat().st_size > 0
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert len(summary["worst_runs_by_final_error"]) == 3
    here = worst_results(spec, summary)
    with LocalBackend(2) as workers:
        there = worst_results(spec, summary, workers)
        assert workers._pool is not None  # (three runs: two worker processes)
    assert [r for r, _ in here] == [r for r, _ in there] == summary["worst_runs_by_final_error"]
    for (_, a), (_, b) in zip(here, there, strict=True):
        for name in ("t", "q", "qd", "e", "r", "tau", "P_hat", "z", "V"):
            x, y = getattr(a, name), getattr(b, name)
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), name
    again = _Recording(2)
    r = run_sweep(spec, tmp_path / "s", backend=again, resume=True, progress=False)
    assert (r.ran, again.mapped) == (0, [])
    assert (tmp_path / "s" / "plots" / "worst_runs.png").stat().st_size > 0


def test_local_backend_starts_no_more_workers_than_chunks(monkeypatch, capsys):
    """Workers are capped at the payloads: one chunk runs in this process, three chunks start
    three processes whatever --workers asks; asking beyond the CPUs says so in one line."""
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    with LocalBackend(12) as backend:
        assert list(backend.map_unordered(abs, [-4])) == [4]
        assert backend._pool is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers 12 is more than the 2 CPUs" in err[0], err
    with LocalBackend(12) as backend:
        assert sorted(backend.map_unordered(abs, [-1, -2, -3])) == [1, 2, 3]
        assert backend._pool._max_workers == 3
    assert "starting 3 worker processes" in capsys.readouterr().err
    with LocalBackend(2) as backend:  # within the CPUs: nothing said
        assert list(backend.map_unordered(abs, [-5])) == [5]
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("workers", ["0", "-3"])
def test_workers_below_one_is_a_one_line_error(tmp_path, capsys, workers):
    sweep = tmp_path / "s.toml"
    sweep.write_text(
        f'base = "{EXAMPLES / "paper.toml"}"\nruns = 2\nseed = 1\n'
        '[vary]\n"plant.input_scaling" = { uniform = [0.3, 1.5] }\n'
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", str(sweep), "--out", str(out), "--workers", workers]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"adaptarm: error: --workers must be at least 1, got {workers}"]
    assert not out.exists()
