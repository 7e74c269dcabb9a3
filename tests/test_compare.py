"""adaptarm compare: a reduced suite end to end through the command line (table, ranking,
reports, resume), one-line errors for bad suites, the recovery time on synthetic traces, and
failures counted as rows."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from adaptarm import cli
from adaptarm.compare import (
    builtin_suites,
    failure_kind,
    load_suite,
    rank,
    recovery_time,
    run_compare_chunk,
    suite_path,
)
from adaptarm.errors import ScenarioError

LAWS = """
[laws.adaptive]
K = 20.0
Ki = 0.0
gamma = 1.0
initial_parameter_scale = 0.5

[laws.frozen]
law = "non-adaptive"
K = 20.0
initial_parameter_scale = 0.5

[laws.later]
enabled = false
law = "a-law-not-yet-written"
"""

ROBOT = """
[robots.two-link]
robot = { model = "two-link-paper" }
plant = { input_scaling = [0.6, 0.6] }
controller = { filter = { lambda = 5.0 } }
trajectory = { kind = "cubic", q0 = [0.0, 0.0], qf = [0.5, 1.0], tf = 0.5 }
simulation = { mode = "sampled", duration = 1.2, rate_hz = 1000.0, output_dt = 0.01, substeps = 1 }
gains = { K = [25.0, 15.0] }
"""

CONDITIONS = """
[conditions.scaling]
vary = { "plant.input_scaling" = { uniform = [0.5, 1.5] } }

[conditions.drift]
step = { joint = 1, factor = 0.5, at = 0.6 }
set = { "plant.torque_limit" = { each = 500.0 } }
"""


def _suite(tmp_path: Path, text: str | None = None, name="suite.toml") -> Path:
    path = tmp_path / name
    path.write_text(
        text
        if text is not None
        else "seeds = 2\nseed = 3\nchunk_size = 2\nrecovery_threshold = 0.01\nworst = 2\n"
        + LAWS
        + ROBOT
        + CONDITIONS
    )
    return path


def _cli(*args) -> int:
    return cli.main(["compare", *map(str, args), "--no-progress", "--workers", "1"])


def test_reduced_suite_end_to_end(tmp_path, capsys):
    """2 laws x 1 robot x 2 conditions (one random, 2 seeds): every run is a row with the
    expected labels and metrics; both laws meet the same drawn A; the ranking is the order of
    the metrics; the reports and figures are written; --resume reruns only a lost chunk."""
    suite = _suite(tmp_path)
    out = tmp_path / "out"
    assert _cli(suite, "--out", out) == 0
    assert "6 runs: 6 run now" in capsys.readouterr().out
    t = pq.read_table(out / "runs.parquet")
    rows = t.to_pylist()
    # scaling is random (2 seeds), drift deterministic (1 run): 2 laws x (2 + 1)
    assert t.num_rows == 6 and [r["run"] for r in rows] == list(range(6))
    for c in (
        "law",
        "robot",
        "condition",
        "seed",
        "rms_error",
        "final_error",
        "peak_torque",
        "rms_torque",
        "parameter_error",
        "recovery_time",
        "recovery",
        "status",
        "failure",
        "rms_error_joints",
    ):
        assert c in t.column_names
    assert {(r["law"], r["condition"], r["seed_index"]) for r in rows} == {
        (lw, "scaling", k) for lw in ("adaptive", "frozen") for k in (0, 1)
    } | {("adaptive", "drift", 0), ("frozen", "drift", 0)}
    assert all(r["status"] == "ok" and r["failure"] == "" for r in rows)
    scaling = [r for r in rows if r["condition"] == "scaling"]
    for k in (0, 1):  # the same draw (seed and inputs) for every law
        same = [r for r in scaling if r["seed_index"] == k]
        assert len({r["inputs"] for r in same}) == 1 and len({r["seed"] for r in same}) == 1
        assert same[0]["inputs"].startswith("plant.input_scaling = [")
    assert scaling[0]["inputs"] != [r for r in scaling if r["seed_index"] == 1][0]["inputs"]
    # the metrics are those of the run: the RMS error norm from the per-joint RMS errors
    for r in rows:
        assert r["rms_error"] == pytest.approx(np.linalg.norm(r["rms_error_joints"]))
        assert r["peak_torque"] == pytest.approx(max(r["peak_torque_joints"]))
        assert r["peak_torque"] >= r["rms_torque"] > 0
    # recovery time only where something changes
    for r in rows:
        if r["condition"] == "drift":
            assert r["change_at"] == 0.6 and r["recovery"] in ("recovered", "never")
        else:
            assert math.isnan(r["change_at"]) and r["recovery"] == "n/a"
    # the adaptive law tracks better than the frozen estimate, seed by seed
    for k in (0, 1):
        a, f = (
            [r["rms_error"] for r in scaling if r["seed_index"] == k and r["law"] == lw][0]
            for lw in ("adaptive", "frozen")
        )
        assert a < f

    ranking = pq.read_table(out / "ranking.parquet").to_pylist()
    for c in (
        "robot",
        "condition",
        "law",
        "metric",
        "n",
        "mean",
        "ci_low",
        "ci_high",
        "rank",
        "tied_with_best",
        "p_value",
    ):
        assert c in ranking[0]
    assert {e["metric"] for e in ranking} == {
        "rms_error",
        "final_error",
        "parameter_error",
        "rms_torque",
    }
    for e in ranking:  # the statistics over the runs of that law and condition, recomputed here
        mine = [
            r[e["metric"]]
            for r in rows
            if r["law"] == e["law"] and r["condition"] == e["condition"]
        ]
        assert e["mean"] == pytest.approx(np.mean(mine))
        assert e["median"] == pytest.approx(np.median(mine))
        assert e["runs"] == e["n"] == len(mine) and e["failed"] == 0
        if len(mine) > 1:
            assert e["ci_low"] < e["mean"] < e["ci_high"]
    scaling = [e for e in ranking if e["condition"] == "scaling" and e["metric"] == "rms_error"]
    # 2 seeds: no test; the adaptive law is the best, the frozen one not ranked
    assert [(e["law"], e["rank"], e["tied_with_best"]) for e in scaling] == [
        ("adaptive", 1, True),
        ("frozen", None, None),
    ]
    assert "not enough seeds" in scaling[1]["comparison"] and math.isnan(scaling[1]["p_value"])
    drift = [e for e in ranking if e["condition"] == "drift" and e["metric"] == "rms_error"]
    # deterministic: one run each, ranked by the values
    assert [(e["law"], e["rank"]) for e in drift] == [("adaptive", 1), ("frozen", 2)]
    assert drift[0]["mean"] <= drift[1]["mean"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["failed"] == 0
    assert summary["skipped"] == {"laws": ["later"], "conditions": []}
    assert [o["law"] for o in summary["overall"]][0] == ranking[0]["law"]
    assert summary["ranking"] == json.loads(json.dumps(summary["ranking"]))
    assert len(summary["ranking"]) == len(ranking)
    md = (out / "report.md").read_text()
    assert "## two-link, scaling" in md and "| 1 | adaptive |" in md
    assert "95 % CI of the mean (rad)" in md and "not enough seeds" in md
    html = (out / "report.html").read_text()
    assert '<table class="ranking">' in html and "two-link, drift" in html
    assert "http://" not in html and "https://" not in html and 'src="plots' not in html
    assert {p.name for p in (out / "plots").iterdir()} == {
        "box_rms_error.png",
        "box_final_error.png",
        "box_parameter_error.png",
        "box_rms_torque.png",
        "worst_runs.png",
    }

    # resume: a lost chunk is run again, and only that one; the table is the same
    (out / "chunks" / "runs-0000002-0000004.parquet").unlink()
    assert _cli(suite, "--out", out) == 2  # a finished compare is not overwritten
    assert "--resume" in capsys.readouterr().err
    assert _cli(suite, "--out", out, "--resume", "--no-plots") == 0
    assert "2 run now, 4 resumed" in capsys.readouterr().out
    _same_table(t, pq.read_table(out / "runs.parquet"))  # the same bits, NaN included
    # a changed suite does not resume this folder
    other = _suite(
        tmp_path, _suite(tmp_path).read_text().replace("seed = 3", "seed = 4"), name="other.toml"
    )
    assert _cli(other, "--out", out, "--resume") == 2
    assert "different compare" in capsys.readouterr().err


def test_names_like_law_or_with_dollars_reach_every_output(tmp_path, capsys):
    """A condition named ``law`` keeps the law names in summary.json's by_condition and in
    the reports; ``$...$`` in law, robot and condition names (not valid mathtext here) is drawn
    as written: the figures and --resume finish."""
    text = (
        "seeds = 1\nseed = 3\nchunk_size = 2\nworst = 1\n"
        + LAWS.replace("[laws.adaptive]", "[laws.'$\\nolaw$']\nlaw = \"adaptive\"")
        + ROBOT.replace("[robots.two-link]", "[robots.'$r$']")
        + "\n[conditions.law]\n\n[conditions.'$c^$']\n"
        "step = { joint = 1, factor = 0.5, at = 0.6 }\n"
    )
    suite = _suite(tmp_path, text)
    out = tmp_path / "out"
    assert _cli(suite, "--out", out) == 0, capsys.readouterr().err
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    laws = ["$\\nolaw$", "frozen"]
    assert sorted(row["law"] for row in summary["by_condition"]) == sorted(laws)
    for row in summary["by_condition"]:
        assert set(row["mean_rank"]) == {"law", "$c^$"}
        assert all(rank in (1.0, 2.0) for rank in row["mean_rank"].values())
    ranks = {
        (e["law"], e["condition"]): e["rank"]
        for e in pq.read_table(out / "ranking.parquet").to_pylist()
        if e["metric"] == "rms_error"
    }
    for row in summary["by_condition"]:  # one robot: the mean rank is the rank
        for c, v in row["mean_rank"].items():
            assert v == ranks[(row["law"], c)]
    md = (out / "report.md").read_text()
    table = md.split("Mean rank on rms_error over the robots under each condition")[1].split(
        "\n## "
    )[0]
    assert "| law | law | $c^$ |" in table
    for lw in laws:
        assert f"| {lw} |" in table
    html = (out / "report.html").read_text()
    assert "$\\nolaw$" in html and "$c^$" in html
    assert "box_rms_error.png" in {p.name for p in (out / "plots").iterdir()}
    (out / "chunks" / "runs-0000000-0000002.parquet").unlink()
    assert _cli(suite, "--out", out, "--resume") == 0, capsys.readouterr().err
    assert "2 run now, 2 resumed" in capsys.readouterr().out


BAD = [
    # (replace this, with this, message part)
    (
        "K = 20.0\nKi = 0.0",
        'K = 20.0\nKi = 0.0\nlaw = "pd-gravityy"',
        "suite.laws.adaptive: unknown law 'pd-gravityy'",
    ),
    (
        "gamma = 1.0",
        "gamma = -1.0",
        "law 'adaptive' on robot 'two-link' under condition 'scaling': controller.gamma",
    ),
    (
        "step = { joint = 1,",
        "step = { joint = 3,",
        "conditions.drift.step.joint: must be at most 2",
    ),
    (
        'set = { "plant.torque_limit" = { each = 500.0 } }',
        'set = { "plant.payloadd" = { at = 0.5, mass = 1.0 } }',
        "under condition 'drift': plant.payloadd: unknown key",
    ),
    (
        "[conditions.drift]",
        "[conditions.drift]\nrobots.three-link = { set = {} }",
        "suite.conditions.drift.robots.three-link: unknown robot 'three-link'",
    ),
    (
        "[conditions.drift]",
        "[conditions.drift]\nwobble = 1",
        "suite.conditions.drift.wobble: unknown key",
    ),
    ("seeds = 2", "seeds = -2", "suite.seeds: must be positive"),
    (
        "seeds = 2",
        'seeds = 2\nrank_by = ["rms_error", "rms_eror"]',
        "suite.rank_by[1]: must be one of",
    ),
    ("seeds = 2", "seeds = 2\nrank_by = []", "suite.rank_by: must be a metric name or a non-empty"),
    ("seeds = 2", "seeds = 2\ntie_tolerance = 1.5", "suite.tie_tolerance: must be below 1"),
    ("uniform = [0.5, 1.5]", "uniform = [1.5, 0.5]", "lower bound 1.5 exceeds upper bound 0.5"),
    (
        '"plant.input_scaling" = { uniform',
        '"plant.input_scalin" = { uniform',
        "the base scenario has no key 'plant.input_scalin'",
    ),
    ('robot = { model = "two-link-paper" }', 'robot = { model = "two-link-papr" }', "robot.model"),
    (
        'set = { "plant.torque_limit" = { each = 500.0 } }',
        'set = { "controller.law" = "composite" }',
        'suite.conditions.drift.set."controller.law": a condition cannot change the law',
    ),
    (
        "[conditions.drift]",
        "[conditions.drift]\n"
        'robots.two-link = { vary = { "controller.law" = { grid = ["a", "b"] } } }',
        'suite.conditions.drift.robots.two-link.vary."controller.law": a condition cannot change',
    ),
    (
        "gains = { K = [25.0, 15.0] }",
        "gains = { K = [25.0, 15.0], Kii = [1.0, 1.0] }",
        "suite.robots.two-link.gains.Kii: unknown law key 'Kii' (did you mean 'Ki'?)",
    ),
    (
        "gains = { K = [25.0, 15.0] }",
        "gains = { gama = 2.0 }",
        "suite.robots.two-link.gains.gama: unknown law key 'gama' (did you mean 'gamma'?)",
    ),
    (
        'set = { "plant.torque_limit" = { each = 500.0 } }',
        'set = { "plant.input_scaling_change" = { kind = "step", at = 0.3, to = [0.3, 0.6] } }',
        "under condition 'drift': suite.conditions.drift.step: the scenario already has a "
        "plant.input_scaling_change",
    ),
    (
        "step = { joint = 1, factor = 0.5, at = 0.6 }",
        "step = { joint = 1, factor = 0.5, at = 0.6 }\nchange_at = 5.0",
        "under condition 'drift': suite.conditions.drift.change_at: "
        "must be inside the run [0, 1.2) s",
    ),
]


@pytest.mark.parametrize("old,new,message", BAD)
def test_bad_suites_exit_2_with_one_line_and_no_folder(tmp_path, capsys, old, new, message):
    text = _suite(tmp_path).read_text()
    assert old in text
    suite = _suite(tmp_path, text.replace(old, new, 1))
    out = tmp_path / "deep" / "out"
    assert _cli(suite, "--out", out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "deep").exists()


def test_suite_choice_and_builtin_suite(tmp_path, capsys):
    assert "standard" in builtin_suites()
    assert _cli("--suite", "standrd", "--out", tmp_path / "o") == 2
    assert "did you mean 'standard'" in capsys.readouterr().err
    assert _cli(_suite(tmp_path), "--suite", "standard", "--out", tmp_path / "o") == 2
    assert "either a suite file or --suite" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_standard_suite_validates_every_enabled_cell():
    """The shipped suite loads: every robot, law and enabled condition makes valid scenarios;
    the laws and conditions this adaptarm cannot run yet are listed as skipped."""
    spec = load_suite(suite_path("standard"))
    assert set(spec.robots) == {"two-link", "three-link", "panda"}
    assert set(spec.laws) == {
        "adaptive",
        "adaptive-sigma",
        "non-adaptive",
        "computed-torque",
        "pd-gravity",
        "slotine-li",
        "composite",
        "concurrent-learning",
    }
    assert set(spec.conditions) == {
        "nominal",
        "scaling",
        "noise",
        "quantisation",
        "delay",
        "torque-limit",
        "drift",
        "payload",
    }
    assert spec.skipped == {"laws": [], "conditions": []}
    # every robot runs every law, the Panda concurrent learning too
    for rob in spec.robots:
        ran = {r.law for r in spec.runs if r.robot == rob}
        assert ran == set(spec.laws)
    # composite adaptation with its least-squares gain on every robot, the Panda included
    comp = [r for r in spec.runs if r.law == "composite"]
    assert {r.robot for r in comp} == set(spec.robots)
    assert all(r.scenario["controller"]["least_squares"] for r in comp)
    for r in spec.runs:
        if r.condition == "drift":
            ch = r.scenario["plant"]["input_scaling_change"]
            A = r.scenario["plant"]["input_scaling"]
            assert r.change_at == ch["at"]
            assert sum(a != b for a, b in zip(A, ch["to"], strict=True)) == 1  # one a_i steps


def test_recovery_time_on_synthetic_traces():
    t = np.linspace(0.0, 5.0, 5001)  # 1 ms
    decay = np.where(t < 2.0, 0.0, 0.1 * np.exp(-(t - 2.0) / 0.5))
    # the norm of a two-joint error: each joint carries decay / sqrt(2)
    e = np.column_stack([decay, decay]) / np.sqrt(2.0)
    expect = 0.5 * math.log(10.0)  # 0.1 exp(-s / 0.5) = 0.01
    assert recovery_time(t, e, 2.0, 0.01) == pytest.approx(expect, abs=1.5e-3)
    # a second excursion after the first recovery: recovered only after it
    bump = e.copy()
    bump[(t > 4.0) & (t < 4.2)] = 0.05
    assert recovery_time(t, bump, 2.0, 0.01) == pytest.approx(4.2 - 2.0, abs=1.5e-3)
    # never below the threshold at the end: NaN ("never")
    assert math.isnan(recovery_time(t, e + 0.02, 2.0, 0.01))
    # never above it after the change: 0
    assert recovery_time(t, e, 2.0, 1.0) == 0.0
    # the error before the change does not count
    early = e.copy()
    early[t < 1.0] = 1.0
    assert recovery_time(t, early, 2.0, 0.01) == pytest.approx(expect, abs=1.5e-3)
    # a non-finite error is not a recovery
    nan = e.copy()
    nan[-1] = np.nan
    assert math.isnan(recovery_time(t, nan, 2.0, 0.01))


def test_failures_are_rows_with_their_kind():
    """A run that diverges is a row with its failure kind and NaN metrics, not a crash."""
    spec = load_suite(
        {
            "laws": {"wild": {"law": "adaptive", "K": 5000.0, "gamma": 1.0}},
            "robots": {
                "arm": {
                    "robot": {"model": "two-link-paper"},
                    "trajectory": {"qf": [1.0, 2.0], "tf": 0.5},
                    "simulation": {
                        "mode": "sampled",
                        "duration": 0.5,
                        "output_dt": 0.01,
                        "substeps": 1,
                    },
                }
            },
            "conditions": {"nominal": {}},
        }
    )
    r = spec.runs[0]
    out = run_compare_chunk(
        {
            "start": 0,
            "stop": 1,
            "unstable_error": 1.0,
            "runs": [
                {
                    "index": 0,
                    "law": r.law,
                    "robot": r.robot,
                    "condition": r.condition,
                    "seed_index": 0,
                    "seed": r.seed,
                    "scenario": r.scenario,
                    "change_at": None,
                    "threshold": 0.01,
                    "inputs": "",
                }
            ],
        }
    )["columns"]
    assert out["failure"][0] in ("non-finite", "unstable"), out["status"]
    assert out["status"][0] != "ok" and math.isnan(out["rms_error"][0]) == (
        out["failure"][0] == "non-finite"
    )
    assert (
        failure_kind("error: the closed loop diverged: the state became non-finite at t = 1 s")
        == "non-finite"
    )
    assert (
        failure_kind(
            "error: the closed loop diverged: the inertia matrix D(q) lost positive "
            "definiteness at t = 1 s"
        )
        == "not-definite"
    )
    assert failure_kind("unstable: the tracking error norm reached 3 rad") == "unstable"
    assert failure_kind("error: controller.K: must be positive") == "error"
    assert failure_kind("ok") == ""


def test_ranking_puts_failed_runs_last():
    import pyarrow as pa

    def row(law, rms, status="ok", seed=0):
        return {
            "law": law,
            "robot": "r",
            "condition": "c",
            "status": status,
            "seed_index": seed,
            "failure": "" if status == "ok" else "unstable",
            "recovery": "n/a",
            **{
                k: rms
                for k in (
                    "rms_error",
                    "final_error",
                    "max_error",
                    "peak_torque",
                    "rms_torque",
                    "parameter_error",
                )
            },
            "recovery_time": math.nan,
        }

    t = pa.Table.from_pylist(
        [
            row("a", 0.5),
            row("a", 0.1, "unstable: x", 1),
            row("b", 0.3),
            row("b", 0.2, seed=1),
            row("c", 0.1),
        ]
    )
    ranked = rank(t, "rms_error", random_cells=set())
    assert [(e["law"], e["rank"]) for e in ranked] == [("c", 1), ("b", 2), ("a", 3)]
    assert ranked[2]["failed"] == 1 and ranked[2]["mean"] == 0.5 and ranked[2]["n"] == 1
    assert ranked[2]["comparison"] == "more failed runs" and not ranked[2]["tied_with_best"]
    assert ranked[1]["mean"] == pytest.approx(0.25)
    with pytest.raises(ScenarioError, match="no law is enabled"):
        load_suite(
            {"laws": {"x": {"enabled": False}}, "robots": {"a": {}}, "conditions": {"n": {}}}
        )


def test_parameter_error_is_to_the_target_of_the_A_at_the_end():
    """After a step of a_1 the limit of Eq. (24) is M(A_hat A(T)^-1) P: the comparison measures
    P_hat(T) against it, not against the target of the A before the step."""
    from adaptarm.compare import run_metrics
    from adaptarm.runner import simulate

    scn = {
        "robot": {"model": "two-link-paper"},
        "plant": {
            "input_scaling": [0.6, 0.6],
            "input_scaling_change": {"kind": "step", "at": 0.5, "to": [0.3, 0.6]},
        },
        "controller": {"K": 20.0, "gamma": 1.0, "initial_parameter_scale": 0.5},
        "trajectory": {"qf": [1.0, 2.0], "tf": 0.8},
        "simulation": {"mode": "sampled", "duration": 1.0, "output_dt": 0.01},
    }
    res = simulate(scn)
    row = run_metrics(res, 0.5, 0.01, 10.0)
    P = np.asarray(res.true_parameters)
    from adaptarm.models import get_model

    model = get_model("two-link-paper")
    after = P * model.block_scaling(np.array([1.0, 1.0]) / np.array([0.3, 0.6]))
    before = P * model.block_scaling(np.array([1.0, 1.0]) / np.array([0.6, 0.6]))
    assert row["parameter_error"] == pytest.approx(np.linalg.norm(res.P_hat[-1] - after))
    assert abs(row["parameter_error"] - np.linalg.norm(res.P_hat[-1] - before)) > 0.1


def _same_table(a, b) -> None:
    assert a.schema == b.schema and a.num_rows == b.num_rows
    for name in a.column_names:
        if name == "engine":
            continue
        x, y = (t[name].to_numpy(zero_copy_only=False) for t in (a, b))
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), name
        else:
            assert [list(v) if isinstance(v, np.ndarray) else v for v in x] == [
                list(v) if isinstance(v, np.ndarray) else v for v in y
            ], name


@pytest.mark.slow
def test_two_processes_and_dask_give_the_one_worker_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    from adaptarm.backends import DaskBackend, LocalBackend
    from adaptarm.compare import run_compare

    spec = load_suite(_suite(tmp_path))
    run_compare(spec, tmp_path / "one", backend=LocalBackend(1), progress=False, plots=False)
    run_compare(spec, tmp_path / "two", backend=LocalBackend(2), progress=False, plots=False)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        run_compare(
            spec,
            tmp_path / "dask",
            backend=DaskBackend(cluster.scheduler_address),
            progress=False,
            plots=False,
        )
    one = pq.read_table(tmp_path / "one" / "runs.parquet")
    for other in ("two", "dask"):
        _same_table(one, pq.read_table(tmp_path / other / "runs.parquet"))


def test_dask_scheduler_that_never_answers_or_has_no_worker_ends_in_the_timeout(
    tmp_path, dask_waits_end
):
    """compare --backend dask: a scheduler that never answers and one without workers each end
    in one line, exit 2, within about --connect-timeout, and leave no folder."""
    suite = _suite(tmp_path)
    dask_waits_end("compare", suite)
    assert (
        _cli(
            suite,
            "--out",
            tmp_path / "o",
            "--backend",
            "dask",
            "--scheduler",
            "tcp://127.0.0.1:99999",
        )
        == 2
    )
    assert not (tmp_path / "o").exists()


def test_a_robot_can_leave_out_one_law(tmp_path):
    """robots.<name>.laws.<law> = { enabled = false }: that robot runs every other law, the
    other robots run it, and the suite still ranks what ran."""
    text = (
        "seeds = 1\nseed = 3\nchunk_size = 2\n"
        + LAWS
        + ROBOT
        + "laws.frozen = { enabled = false }\n"
        + ROBOT.replace("[robots.two-link]", "[robots.other]")
        + "\n[conditions.nominal]\n"
    )
    spec = load_suite(_suite(tmp_path, text))
    ran = {(r.robot, r.law) for r in spec.runs}
    assert ran == {("two-link", "adaptive"), ("other", "adaptive"), ("other", "frozen")}
    bad = text.replace("laws.frozen = { enabled = false }", "laws.frozen = { enabled = 3 }")
    with pytest.raises(ScenarioError, match=r"suite.robots.two-link.laws.frozen.enabled"):
        load_suite(_suite(tmp_path, bad, name="bad.toml"))


def test_identically_configured_laws_are_always_tied(tmp_path):
    """The same law under two names meets the same draws and gives the same runs: on every
    metric, in a random condition with too few seeds for a test and in a deterministic one,
    the two share rank 1 and are tied with the best; beside a third law they share whatever
    rank and comparison to the best they get."""
    import pyarrow as pa

    from adaptarm.compare import run_compare

    twin = LAWS.split("[laws.frozen]")[0].replace(
        "[laws.adaptive]", '[laws.twin]\nlaw = "adaptive"'
    )
    text = "seeds = 2\nseed = 3\nchunk_size = 4\nworst = 0\n" + LAWS + twin + ROBOT + CONDITIONS
    spec = load_suite(_suite(tmp_path, text))
    run_compare(spec, tmp_path / "out", progress=False, plots=False)
    table = pq.read_table(tmp_path / "out" / "runs.parquet")
    twins = table.filter(pa.compute.not_equal(table["law"], "frozen"))
    for ranking, alone in (
        (pq.read_table(tmp_path / "out" / "ranking.parquet").to_pylist(), False),
        (rank(twins, random_cells=spec.random_cells), True),
    ):
        pairs = {}
        for e in ranking:
            pairs.setdefault((e["condition"], e["metric"]), {})[e["law"]] = e
        assert len(pairs) == 2 * 4
        for (cond, metric), laws in pairs.items():
            a, b = laws["adaptive"], laws["twin"]
            assert a["mean"] == b["mean"] and a["rank"] == b["rank"], (cond, metric)
            assert a["tied_with_best"] == b["tied_with_best"]
            if alone:
                assert a["rank"] == b["rank"] == 1 and a["tied_with_best"] is True
                assert b["tied_with_best"] is True and "tied" in b["comparison"] + a["comparison"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["units"]["rms_error"] == "rad" and summary["units"]["rms_torque"] == "N m"
    assert summary["rank_by"] == ["rms_error", "final_error", "parameter_error", "rms_torque"]


def test_a_clearly_worse_law_ranks_below_with_five_seeds_and_not_with_fewer(tmp_path):
    """Non-adaptive (P_hat frozen at 0.5 P) against the paper's law on the paper's arm with
    A drawn per seed: with 5 seeds the paired t-test puts it below (p < 0.05, SciPy's
    ttest_rel on the same numbers); with 3 of those seeds no test is possible."""
    import pyarrow as pa
    from scipy import stats

    from adaptarm.compare import run_compare

    text = (
        'seeds = 5\nseed = 3\nchunk_size = 5\nworst = 0\nrank_by = "rms_error"\n'
        + LAWS
        + ROBOT
        + CONDITIONS.split("[conditions.drift]")[0]
    )
    spec = load_suite(_suite(tmp_path, text))
    run_compare(spec, tmp_path / "out", progress=False, plots=False)
    t = pq.read_table(tmp_path / "out" / "runs.parquet")
    # the drawn A as numbers, one column per joint (the same for both laws of a seed)
    a1 = t["plant.input_scaling_1"].to_pylist()
    assert all(0.5 <= a <= 1.5 for a in a1) and len(set(a1)) == 5
    ranking = {e["law"]: e for e in pq.read_table(tmp_path / "out" / "ranking.parquet").to_pylist()}
    best, worse = ranking["adaptive"], ranking["frozen"]
    assert (best["rank"], worse["rank"]) == (1, 2)
    assert worse["tied_with_best"] is False and worse["p_value"] < 0.05
    assert worse["diff_ci_low"] > 0 and worse["n"] == 5
    rows = t.to_pylist()
    x = [[r["rms_error"] for r in rows if r["law"] == lw] for lw in ("frozen", "adaptive")]
    assert worse["p_value"] == pytest.approx(stats.ttest_rel(*x).pvalue)
    assert best["ci_low"] == pytest.approx(
        stats.t.interval(0.95, 4, loc=np.mean(x[1]), scale=stats.sem(x[1]))[0]
    )
    few = t.filter(pa.compute.less(t["seed_index"], 3))
    ranked = {e["law"]: e for e in rank(few, "rms_error", random_cells=spec.random_cells)}
    assert ranked["adaptive"]["rank"] == 1
    assert ranked["frozen"]["rank"] is None and ranked["frozen"]["tied_with_best"] is None
    assert ranked["frozen"]["comparison"].startswith("not enough seeds")
    assert math.isnan(ranked["frozen"]["p_value"])


def test_standard_suite_runs_enough_seeds_for_a_test():
    """Its random conditions run at least the seeds a paired test needs."""
    from adaptarm.compare import MIN_SEEDS

    spec = load_suite(suite_path("standard"))
    assert spec.seeds >= MIN_SEEDS and spec.random_cells
    assert spec.rank_by == ("rms_error", "final_error", "parameter_error", "rms_torque")
    for r, c in spec.random_cells:
        assert {x.seed_index for x in spec.runs if (x.robot, x.condition) == (r, c)} == set(
            range(spec.seeds)
        )


@pytest.mark.slow
def test_standard_suite_report_shows_intervals_and_ties(tmp_path):
    """The standard suite on its two-link arm, nominal (deterministic) and scaling (random,
    every seed): every law gets a 95 % interval and a paired test in the random cell, the
    reports show them with their units, and ties are marked. Sigma-modification tracks as
    well as the plain law over the run (a tie on rms_error) but its leakage leaves a larger
    final error, a difference the side-by-side metrics show."""
    from adaptarm.compare import run_compare
    from adaptarm.scenario import read_toml

    raw = read_toml(suite_path("standard"))
    raw["robots"] = {"two-link": raw["robots"]["two-link"]}
    raw["conditions"] = {k: raw["conditions"][k] for k in ("nominal", "scaling")}
    raw["worst"] = 0
    spec = load_suite(raw)
    run_compare(spec, tmp_path / "out", progress=False, plots=False)
    ranking = pq.read_table(tmp_path / "out" / "ranking.parquet").to_pylist()
    scaling = [e for e in ranking if e["condition"] == "scaling"]
    assert scaling and all(e["n"] == spec.seeds for e in scaling if e["failed"] == 0)
    for e in scaling:
        if e["failed"] == 0:
            assert e["ci_low"] <= e["mean"] <= e["ci_high"]
        if e["law"] != e["best"] and e["n"] >= 5:
            assert 0.0 <= e["p_value"] <= 1.0 and e["rank"] is not None
    assert not any("not enough seeds" in e["comparison"] for e in ranking)
    assert any(e["tied_with_best"] and e["law"] != e["best"] for e in ranking)
    nominal = {(e["law"], e["metric"]): e for e in ranking if e["condition"] == "nominal"}
    rank_of = {k: e["rank"] for k, e in nominal.items()}
    assert rank_of["adaptive-sigma", "rms_error"] == rank_of["adaptive", "rms_error"]
    assert rank_of["adaptive", "final_error"] < rank_of["adaptive-sigma", "final_error"]
    md = (tmp_path / "out" / "report.md").read_text()
    html = (tmp_path / "out" / "report.html").read_text()
    for text in (md, html):
        assert "95 % CI of the mean (rad)" in text and "p (paired t-test)" in text
        assert "tied: within tie_tolerance" in text and "mean rank over ranked cells" in text
        assert "median over runs (N m)" in text
