"""Every scenario key of the faults, robust adaptation and drift monitor is validated: a bad value
gives a one-line ScenarioError naming its key path, and exit status 2 from the command line."""

import copy
import json

import numpy as np
import pytest

import adaptarm
from adaptarm import cli
from adaptarm.errors import ScenarioError

P_HAT0 = [2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6]
GOOD = {
    "plant": {"input_scaling": [0.6, 0.6]},
    "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 0.5, "initial_parameters": P_HAT0},
    "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {
        "duration": 0.5,
        "mode": "sampled",
        "rate_hz": 1000.0,
        "substeps": 1,
        "output_dt": 0.01,
    },
}

FULL = copy.deepcopy(GOOD)
FULL["plant"].update(
    noise={"position": 1e-4, "velocity": 1e-3, "seed": 0},
    encoder_counts=65536,
    velocity="measured",
    delay_samples=1,
    torque_limit=[60.0, 60.0],
    disturbance={"kind": "sine", "amplitude": [2.0, 1.0], "frequency": 0.5},
    input_scaling_change={"kind": "ramp", "at": 0.2, "to": [0.3, 0.6], "duration": 0.2},
)
FULL["controller"].update(robust={"kind": "sigma", "sigma": 0.1}, anti_windup="conditional")
FULL["drift_monitor"] = {"tolerance": 0.2}


def _with(section, key, value, base=GOOD):
    s = copy.deepcopy(base)
    s.setdefault(section, {})[key] = value
    return s


P = "plant"
C = "controller"
BAD = [
    (_with(P, "noise", 3), "plant.noise: must be a table"),
    (_with(P, "noise", {"position": -1.0}), "plant.noise.position: must not be negative"),
    (
        _with(P, "noise", {"positon": 1e-4}),
        "plant.noise.positon: unknown key (did you mean 'position'?)",
    ),
    (_with(P, "noise", {"seed": 1.5}), "plant.noise.seed: must be a whole number"),
    (_with(P, "noise", {"velocity": "x"}), "plant.noise.velocity: must be a number"),
    (_with(P, "encoder_counts", 0), "plant.encoder_counts: must be positive"),
    (_with(P, "encoder_counts", 100.5), "plant.encoder_counts: must be a whole number"),
    (_with(P, "velocity", "estimated"), "plant.velocity: must be one of"),
    (_with(P, "delay_samples", -1), "plant.delay_samples: must not be negative"),
    (_with(P, "delay_samples", True), "plant.delay_samples: must be a number"),
    (_with(P, "torque_limit", [60.0]), "plant.torque_limit: must have 2 entries"),
    (_with(P, "torque_limit", [0.0, 60.0]), "plant.torque_limit[0]: must be positive"),
    (
        _with(P, "disturbance", {"kind": "square", "amplitude": [1, 1]}),
        "plant.disturbance.kind: must be one of",
    ),
    (
        _with(P, "disturbance", {"kind": "sine", "amplitude": [1, 1]}),
        "plant.disturbance.frequency: missing required key",
    ),
    (
        _with(P, "disturbance", {"kind": "sine", "amplitude": [1, 1], "frequency": 0}),
        "plant.disturbance.frequency: must be positive",
    ),
    (
        _with(P, "disturbance", {"kind": "constant", "amplitude": [1]}),
        "plant.disturbance.amplitude: must have 2 entries",
    ),
    (
        _with(P, "disturbance", {"kind": "constant", "amplitude": [1, 1], "frequency": 1.0}),
        "plant.disturbance.frequency: only with kind = 'sine'",
    ),
    (
        _with(P, "input_scaling_change", {"kind": "step", "at": 0.1, "to": [0.3]}),
        "plant.input_scaling_change.to: must have 2 entries",
    ),
    (
        _with(P, "input_scaling_change", {"kind": "step", "at": 0.1, "to": [0.0, 0.3]}),
        "plant.input_scaling_change.to[0]: must be positive",
    ),
    (
        _with(P, "input_scaling_change", {"kind": "ramp", "at": 0.1, "to": [0.3, 0.3]}),
        "plant.input_scaling_change.duration: missing required key",
    ),
    (
        _with(P, "input_scaling_change", {"kind": "step", "at": 3.0, "to": [0.3, 0.3]}),
        "plant.input_scaling_change.at: must be inside the run",
    ),
    (
        _with(P, "input_scaling_change", {"kind": "jump", "at": 0.1, "to": [0.3, 0.3]}),
        "plant.input_scaling_change.kind: must be one of",
    ),
    (_with(C, "robust", {"kind": "sigma"}), "controller.robust.sigma: missing required key"),
    (
        _with(C, "robust", {"kind": "sigma", "sigma": -0.1}),
        "controller.robust.sigma: must be positive",
    ),
    (_with(C, "robust", {"kind": "leakage"}), "controller.robust.kind: must be one of"),
    (_with(C, "robust", {"kind": "e-mod", "nu": "big"}), "controller.robust.nu: must be a number"),
    (
        _with(C, "robust", {"kind": "deadzone", "width": 0.0}),
        "controller.robust.width: must be positive",
    ),
    (
        _with(C, "robust", {"kind": "deadzone", "width": [0.1]}),
        "controller.robust.width: must have 2 entries",
    ),
    (
        _with(C, "robust", {"kind": "projection", "lower": [0.0] * 8, "upper": [5.0] * 7}),
        "controller.robust.upper: must have 8 entries",
    ),
    (
        _with(C, "robust", {"kind": "projection", "lower": [0.0] * 8, "upper": [0.0] + [5.0] * 7}),
        "controller.robust.upper[0]: must exceed lower[0]",
    ),
    (
        _with(C, "robust", {"kind": "projection", "lower": [0.0] * 8, "upper": [1.5] * 8}),
        "controller.initial_parameters[0]: must lie in the projection box of "
        "controller.robust ([0.0, 1.5]), got 2.0",
    ),
    (
        _with(C, "robust", {"kind": "sigma", "sigma": 0.1, "nu": 1.0}),
        "controller.robust.nu: only with kind = 'e-mod'",
    ),
    (_with(C, "robust", 0.1), "controller.robust: must be a table"),
    (_with(C, "anti_windup", "yes"), "controller.anti_windup: must be one of"),
    (_with(C, "anti_windup", "conditional"), "controller.anti_windup: needs plant.torque_limit"),
    (
        _with(C, "Ki", [[5.0, 1.0], [1.0, 5.0]], _with(C, "anti_windup", "conditional")),
        "controller.anti_windup: 'conditional' needs a diagonal Ki",
    ),
    (
        _with(P, "delay_samples", 1, {**GOOD, "simulation": {"duration": 0.5}}),
        "plant.delay_samples: a sensor fault acts once per sample",
    ),
    (
        _with(P, "velocity", "differentiated", _with(P, "noise", {"velocity": 1e-3})),
        "plant.noise.velocity: unused with plant.velocity = 'differentiated'",
    ),
    (_with("drift_monitor", "tolerance", -0.1), "drift_monitor.tolerance: must be positive"),
    (
        _with("drift_monitor", "expected_ratio", [1.0]),
        "drift_monitor.expected_ratio: must have 2 entries",
    ),
    (
        _with("drift_monitor", "nominal_parameters", [1.0] * 7),
        "drift_monitor.nominal_parameters: must have 8 entries",
    ),
    (
        _with("drift_monitor", "tolerence", 0.1),
        "drift_monitor.tolerence: unknown key (did you mean 'tolerance'?)",
    ),
    (_with("drift_monitor", "enabled", "yes"), "drift_monitor.enabled: must be true or false"),
]


@pytest.mark.parametrize(
    "scn, message", BAD, ids=[m.split(":")[0] + f"-{i}" for i, (_, m) in enumerate(BAD)]
)
def test_bad_value_is_a_one_line_error_naming_the_key(scn, message):
    with pytest.raises(ScenarioError) as info:
        adaptarm.load_scenario(scn)
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text


def test_robust_is_rejected_for_a_law_that_does_not_adapt():
    s = _with(C, "robust", {"kind": "sigma", "sigma": 0.1})
    s["controller"]["law"] = "non-adaptive"
    del s["controller"]["gamma"]
    with pytest.raises(ScenarioError, match=r"^controller.robust: only with law = 'adaptive'"):
        adaptarm.load_scenario(s)


def test_defaults_switch_every_fault_off():
    scn = adaptarm.load_scenario(GOOD)
    plant = scn["plant"]
    assert plant["noise"] is None and plant["encoder_counts"] is None
    assert plant["delay_samples"] == 0
    assert plant["velocity"] == "measured" and plant["torque_limit"] is None
    assert plant["disturbance"] is None and plant["input_scaling_change"] is None
    assert scn["controller"]["robust"] is None and scn["controller"]["anti_windup"] == "none"
    assert type(adaptarm.scenario.build_plant(scn, scn.model())).__name__ == "AnalyticPlant"
    assert adaptarm.scenario.build_sensor(scn) is None


def test_example_real_robot_scenario_runs():
    from pathlib import Path

    scn = adaptarm.load_scenario(Path(__file__).parents[1] / "examples" / "real_robot.toml")
    d = scn.to_dict()
    d["simulation"]["duration"] = 0.5
    d["plant"]["input_scaling_change"]["at"] = 0.25
    res = adaptarm.simulate(d)
    assert res.solver["sensor"]["delay_samples"] == 1 and np.abs(res.tau).max() <= 60.0
    assert res.controller["robust"] == {"kind": "sigma", "sigma": 0.002}


def test_normalised_scenario_validates_again_unchanged():
    scn = adaptarm.load_scenario(FULL)
    assert adaptarm.load_scenario(scn.to_dict()).data == scn.data
    plain = adaptarm.load_scenario(GOOD)
    assert adaptarm.load_scenario(plain.to_dict()).data == plain.data


def _toml(d) -> str:
    lines = []
    for sec, body in d.items():
        lines.append(f"[{sec}]")
        for k, v in body.items():
            lines.append(f"{k} = {_val(v)}")
    return "\n".join(lines) + "\n"


def _val(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_val(x)}" for k, x in v.items()) + " }"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return repr(v)


@pytest.fixture
def run_cli(monkeypatch, capsys):
    # only the subcommand under test (other subcommand modules may be absent on this branch)
    monkeypatch.setattr(cli, "COMMANDS", ["run"])

    def run(argv):
        code = cli.main(argv)
        return code, capsys.readouterr()

    return run


def test_cli_bad_key_exits_2_with_one_line(tmp_path, run_cli):
    path = tmp_path / "bad.toml"
    path.write_text(_toml(_with(P, "torque_limit", [60.0, -1.0], base=FULL)))
    code, out = run_cli(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    assert code == 2
    assert out.err.strip() == "adaptarm: error: plant.torque_limit[1]: must be positive, got -1.0"
    assert out.err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_cli_runs_every_fault_and_reports_the_drift_monitor(tmp_path, run_cli):
    path = tmp_path / "full.toml"
    path.write_text(_toml(FULL))
    code, out = run_cli(["run", str(path), "--out", str(tmp_path / "out")])
    assert code == 0, out.err
    assert (tmp_path / "out" / "drift_monitor.png").stat().st_size > 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    drift = metrics["drift_monitor"]
    assert len(drift["ratio_estimate"]) == 2 and drift["tolerance"] == 0.2
    assert drift["true_ratio"] == [1.0, 2.0]  # the ramp moved a_1 to half
    assert metrics["max_abs_torque"][0] <= 60.0
