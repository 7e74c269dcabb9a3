"""``--set KEY=VALUE`` on run, paper, sweep and compare: parsing, applying, validation like the
file's, and the record of what was set."""

import json
from pathlib import Path

import pytest

from adaptarm.cli import main
from adaptarm.commands._overrides import apply_settings, load_with_settings, parse_setting
from adaptarm.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


def _run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# ------------------------------------------------------------------------ parsing, applying
BASE = {
    "controller": {"law": "adaptive", "K": [20.0, 20.0], "filter": {"lambda": 5.0}},
    "simulation": {"duration": 5.0},
}


def test_a_nested_key_changes_only_that_key_and_leaves_the_input_alone():
    out, settings = apply_settings(BASE, ["controller.filter.lambda=7.5"])
    assert out["controller"]["filter"] == {"lambda": 7.5}
    assert out["controller"]["K"] == [20.0, 20.0] and out["simulation"] == {"duration": 5.0}
    assert BASE["controller"]["filter"] == {"lambda": 5.0}  # a copy was changed
    assert settings[0].path == ("controller", "filter", "lambda") and settings[0].value == 7.5
    assert settings[0].record() == {"key": "controller.filter.lambda", "value": 7.5}


def test_a_new_key_joins_an_existing_table_and_missing_tables_are_made():
    out, _ = apply_settings(BASE, ["controller.gamma=2", "plant.payload.mass=1.5"])
    assert out["controller"]["gamma"] == 2 and out["controller"]["law"] == "adaptive"
    assert out["plant"] == {"payload": {"mass": 1.5}}


def test_a_key_through_a_value_that_is_not_a_table_is_one_line():
    with pytest.raises(
        ScenarioError,
        match=r"^--set controller\.K\.x=1: controller\.K is not a "
        r"table \(it is \[20\.0, 20\.0\]\), so it has no key",
    ):
        apply_settings(BASE, ["controller.K.x=1"])
    with pytest.raises(ScenarioError, match=r"controller\.law is not a table"):
        apply_settings(BASE, ["controller.law.kind=2"])


@pytest.mark.parametrize(
    "text, message",
    [
        ("controller.gamma", r"must be KEY=VALUE"),
        ("=2", r"'' is not a key"),
        ("controller..gamma=2", r"'controller\.\.gamma' is not a key"),
        ("controller gamma=2", r"is not a key"),
        ("controller.gamma=", r"VALUE is empty"),
        ("controller.K=[1, 2", r"VALUE '\[1, 2' is not a valid TOML value"),
        ("controller.filter={lambda = }", r"is not a valid TOML value"),
        ('trajectory.kind="cubic', r"is not a valid TOML value"),
        ("controller.gamma=2\nx = 3", r"one TOML value on one line"),
    ],
)
def test_a_malformed_setting_is_one_line_naming_it(text, message):
    with pytest.raises(ScenarioError, match=message) as info:
        apply_settings(BASE, [text])
    assert str(info.value).startswith("--set ") and "\n" not in str(info.value)


def test_a_repeated_key_takes_the_last_value_in_order():
    out, _ = apply_settings(BASE, ["controller.K=[1, 1]", "controller.K=[2, 2]"])
    assert out["controller"]["K"] == [2, 2]
    out, _ = apply_settings(
        BASE, ["controller.filter={ lambda = 3 }", "controller.filter.lambda=4"]
    )
    assert out["controller"]["filter"] == {"lambda": 4}
    out, _ = apply_settings(
        BASE, ["controller.filter.lambda=4", "controller.filter={ lambda = 3 }"]
    )
    assert out["controller"]["filter"] == {"lambda": 3}


@pytest.mark.parametrize(
    "text, value",
    [
        ("controller.K=[10, 10]", [10, 10]),
        ("controller.K=[[10.0, 0.0], [0.0, 10.0]]", [[10.0, 0.0], [0.0, 10.0]]),
        ("controller.filter={ lambda = 5.0 }", {"lambda": 5.0}),
        ('controller.robust={ kind = "sigma", sigma = 0.1 }', {"kind": "sigma", "sigma": 0.1}),
        ('trajectory.kind="waypoints"', "waypoints"),
        ("trajectory.kind=waypoints", "waypoints"),  # a bare word: a string
        ("trajectory.kind = 'sines'", "sines"),
        ("controller.anti_windup=true", True),
        ("controller.gamma=2.0", 2.0),
        ("controller.gamma=2", 2),
        ("controller.gamma=1e-3  # small", 1e-3),
        ("simulation.method=RK45", "RK45"),
    ],
)
def test_values_are_toml_arrays_tables_strings_and_numbers(text, value):
    s = parse_setting(text)
    assert s.value == value and type(s.value) is type(value)


def test_a_record_is_json_whatever_the_value():
    rec = [
        parse_setting(t).record()
        for t in ("a.b=inf", "a.c=-inf", "a.d=nan", "a.e=1979-05-27", "a.f={ x = [1, nan] }")
    ]
    assert [r["value"] for r in rec] == ["inf", "-inf", "nan", "1979-05-27", {"x": [1, "nan"]}]
    json.dumps(rec, allow_nan=False)


def test_quoted_key_parts_may_hold_dots_and_equals_signs():
    s = parse_setting('vary."controller.gamma".loguniform=[0.1, 10]')
    assert s.path == ("vary", "controller.gamma", "loguniform") and s.value == [0.1, 10]
    s = parse_setting('set."a=b"=1')
    assert s.path == ("set", "a=b") and s.value == 1


def test_a_validation_error_names_the_setting_that_caused_it():
    def load(edit):
        table = edit(dict(BASE)) if edit else dict(BASE)
        if "gama" in table["controller"]:
            raise ScenarioError("controller.gama: unknown key (did you mean 'gamma'?)")
        if table["simulation"].get("mode") == "sampled":
            raise ScenarioError("simulation.rtol: only with mode = 'continuous'")
        return table

    with pytest.raises(ScenarioError) as info:
        load_with_settings(load, ["controller.gama=2"])
    assert str(info.value) == (
        "controller.gama: unknown key (did you mean 'gamma'?) (from --set controller.gama=2)"
    )
    with pytest.raises(ScenarioError) as info:
        load_with_settings(load, ["simulation.mode=sampled", "controller.K=[1, 1]"])
    assert str(info.value).endswith(
        "(after --set simulation.mode=sampled, --set controller.K=[1, 1]; the file alone is valid)"
    )
    table, settings = load_with_settings(load, ["controller.gamma=2"])
    assert table["controller"]["gamma"] == 2 and [s.key for s in settings] == ["controller.gamma"]


# ------------------------------------------------------------------------------- adaptarm run
def test_run_with_set_gives_the_metrics_of_the_edited_file(tmp_path, capsys):
    text = PAPER.read_text()
    assert "gamma = 0.5 " in text
    edited = tmp_path / "paper-gamma2.toml"
    edited.write_text(text.replace("gamma = 0.5 ", "gamma = 2.0 "))
    a, b, c = tmp_path / "set", tmp_path / "edited", tmp_path / "plain"
    code, _, err = _run_cli(
        capsys, "run", PAPER, "--set", "controller.gamma=2.0", "--out", a, "--no-plots"
    )
    assert code == 0, err
    code, _, err = _run_cli(capsys, "run", edited, "--out", b, "--no-plots")
    assert code == 0, err
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert ma == mb
    assert json.loads((a / "scenario.json").read_text()) == json.loads(
        (b / "scenario.json").read_text()
    )
    assert json.loads((a / "run.json").read_text())["set"] == [
        {"key": "controller.gamma", "value": 2.0}
    ]
    assert json.loads((b / "run.json").read_text())["set"] == []
    # the change mattered: the file as it is ends with other estimates
    code, _, err = _run_cli(capsys, "run", PAPER, "--out", c, "--no-plots")
    assert code == 0, err
    mc = json.loads((c / "metrics.json").read_text())
    assert mc["final_parameters"] != ma["final_parameters"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--set", "controller.gama=2.0"],
            "adaptarm: error: controller.gama: unknown key (did you mean 'gamma'?) "
            "(from --set controller.gama=2.0)",
        ),
        (
            ["--set", "controller.K=[20.0]"],
            "adaptarm: error: controller.K: must have 2 entries, got 1 "
            "(from --set controller.K=[20.0])",
        ),
        (
            ["--set", "simulation.mode=sampled"],
            "adaptarm: error: simulation.rtol: only with mode = 'continuous' (after --set "
            "simulation.mode=sampled; the file alone is valid)",
        ),
        (
            ["--set", "controller.K.x=1"],
            "adaptarm: error: --set controller.K.x=1: controller.K is not a table "
            "(it is [20.0, 20.0]), so it has no key 'x'",
        ),
        (
            ["--set", "gamma"],
            "adaptarm: error: --set gamma: must be KEY=VALUE, e.g. --set controller.gamma=2.0",
        ),
    ],
)
def test_run_refuses_a_bad_setting_in_one_line(tmp_path, capsys, argv, message):
    code, out, err = _run_cli(capsys, "run", PAPER, *argv, "--out", tmp_path / "o")
    assert code == 2 and err.strip() == message and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_run_command_line_misspelt_key_is_one_line_in_a_fresh_process(tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "adaptarm",
            "run",
            str(PAPER),
            "--set",
            "controller.gama=2.0",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 2
    assert out.stderr.splitlines() == [
        "adaptarm: error: controller.gama: unknown key (did you "
        "mean 'gamma'?) (from --set controller.gama=2.0)"
    ]


# ----------------------------------------------------------------------------- adaptarm paper
def test_paper_set_changes_both_runs_of_the_packaged_scenario():
    from adaptarm.paper import paper_scenarios

    (scns, settings) = load_with_settings(
        lambda edit: paper_scenarios(0.5, edit=edit),
        ["controller.K=[10, 12]", "controller.gamma=2.0"],
    )
    assert scns["adaptive"]["controller"]["K"] == scns["non_adaptive"]["controller"]["K"]
    assert scns["adaptive"]["controller"]["gamma"] == 2.0
    assert scns["non_adaptive"]["controller"]["law"] == "non-adaptive"
    assert [s.key for s in settings] == ["controller.K", "controller.gamma"]


def test_paper_records_what_was_set(tmp_path, capsys):
    out = tmp_path / "p"
    code, _, err = _run_cli(
        capsys,
        "paper",
        "--duration",
        "0.5",
        "--no-plots",
        "--set",
        "controller.Ki=[0, 0]",
        "--out",
        out,
    )
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["set"] == [{"key": "controller.Ki", "value": [0, 0]}]
    assert (
        "changed from the paper's scenario by --set: controller.Ki = [0, 0]"
        in (out / "report.md").read_text()
    )
    assert "Ki = [0.0, 0.0]" in (out / "report.html").read_text()  # both runs ran it


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--set", "controller.gama=1"],
            "controller.gama: unknown key (did you mean 'gamma'?) (from --set controller.gama=1)",
        ),
        (
            ["--duration", "1", "--set", "simulation.duration=2"],
            "give the horizon by --duration or by --set simulation.duration, not both",
        ),
    ],
)
def test_paper_refuses_a_bad_setting_in_one_line(tmp_path, capsys, argv, message):
    code, _, err = _run_cli(capsys, "paper", *argv, "--out", tmp_path / "p")
    assert code == 2 and err.strip() == f"adaptarm: error: {message}"


# ------------------------------------------------------------------------ sweep and compare
SWEEP = ROOT / "examples" / "sweeps" / "paper.toml"


def test_sweep_set_changes_the_base_scenario_and_the_sweep_file():
    from adaptarm.commands.sweep import _load, _route

    spec, settings = load_with_settings(
        lambda edit: _load(str(SWEEP), edit),
        ["controller.gamma=2.0", "runs=7", "seed=3"],
        route=_route,
    )
    assert spec.base["controller"]["gamma"] == 2.0 and spec.runs == 7 and spec.seed == 3
    plain, _ = load_with_settings(lambda edit: _load(str(SWEEP), edit), [], route=_route)
    assert plain.base["controller"]["gamma"] == 0.5 and plain.runs == 10000
    assert spec.base["simulation"] == plain.base["simulation"]  # the file's [set] still holds


@pytest.mark.parametrize(
    "setting, message",
    [
        (
            "controller.gama=2",
            "sweep base scenario: controller.gama: unknown key (did you mean "
            "'gamma'?) (from --set controller.gama=2)",
        ),
        ("runs=0", "sweep.runs: must be positive, got 0 (from --set runs=0)"),
        (
            "controller.K.x=1",
            "controller.K.x: controller.K is not a table (from --set controller.K.x=1)",
        ),
    ],
)
def test_sweep_refuses_a_bad_setting_in_one_line(tmp_path, capsys, setting, message):
    code, _, err = _run_cli(capsys, "sweep", SWEEP, "--set", setting, "--out", tmp_path / "s")
    assert code == 2 and err.strip() == f"adaptarm: error: {message}"


def test_compare_set_addresses_the_suite_tables(capsys, tmp_path):
    from adaptarm.commands.compare import _load
    from adaptarm.compare import suite_path

    path = suite_path("standard")
    spec, _ = load_with_settings(lambda edit: _load(path, edit), ["seeds=2"])
    plain, _ = load_with_settings(lambda edit: _load(path, edit), [])
    assert spec.seeds == 2 and plain.seeds != 2
    assert len(spec.runs) < len(plain.runs)
    code, _, err = _run_cli(
        capsys, "compare", "--suite", "standard", "--set", "seeds=0", "--out", tmp_path / "c"
    )
    assert code == 2 and err.strip() == (
        "adaptarm: error: suite.seeds: must be positive, got 0 (from --set seeds=0)"
    )
    code, _, err = _run_cli(
        capsys,
        "compare",
        "--suite",
        "standard",
        "--set",
        "laws.adaptive.gama=1",
        "--out",
        tmp_path / "c",
    )
    assert code == 2 and err.strip().endswith(
        "controller.gama: unknown key (did you mean 'gamma'?) (after --set laws.adaptive.gama=1; "
        "the file alone is valid)"
    )
    assert len(err.strip().splitlines()) == 1
