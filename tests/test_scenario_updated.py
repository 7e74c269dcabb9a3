"""Scenario.updated: a scenario with some keys set anew is exactly what validating the merged
dict gives (the same normalised data, the same one-line error), validating only the sections
the keys touch."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from adaptarm.errors import ScenarioError
from adaptarm.scenario import build, load_scenario, validate
from adaptarm.simulation.result import to_plain

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _merged(data, values):
    """The test's own merge: a deep copy of the dict with each value put at its dotted path."""
    out = copy.deepcopy(data)
    for key, val in values.items():
        d = out
        parts = key.split(".")
        for k in parts[:-1]:
            d = d.setdefault(k, {})
        d[parts[-1]] = copy.deepcopy(val)
    return out


def _vec(rng, n, lo=-0.5, hi=2.0):
    return rng.uniform(lo, hi, n).tolist()


#: key -> a draw of a value for it (valid or not), given the rng, n and p
KEYS = {
    "plant.input_scaling": lambda r, n, p: _vec(r, n if r.random() < 0.9 else n + 1, -0.2, 2),
    "plant.viscous": lambda r, n, p: _vec(r, n, -0.1, 0.5),
    "plant.torque_limit": lambda r, n, p: None if r.random() < 0.5 else _vec(r, n, 1, 50),
    "plant.velocity": lambda r, n, p: ["measured", "differentiated"][int(r.integers(2))],
    "controller.gamma": lambda r, n, p: (
        float(r.normal(1.0, 1.0)) if r.random() < 0.8 else _vec(r, p, 0.1, 2)
    ),
    "controller.K": lambda r, n, p: _vec(r, n, -2, 30),
    "controller.Ki": lambda r, n, p: float(r.uniform(-1, 5)),
    "controller.initial_parameters": lambda r, n, p: _vec(r, p if r.random() < 0.9 else p - 1),
    "controller.law": lambda r, n, p: ["adaptive", "non-adaptive", "composite", "computed-torque"][
        int(r.integers(4))
    ],
    "controller.friction": lambda r, n, p: bool(r.random() < 0.5),
    "controller.anti_windup": lambda r, n, p: ["none", "conditional"][int(r.integers(2))],
    "controller.filter.lambda": lambda r, n, p: float(r.uniform(-1, 10)),
    "controller.robust": lambda r, n, p: (
        None if r.random() < 0.5 else {"kind": "sigma", "sigma": float(r.uniform(-0.1, 1))}
    ),
    "trajectory.tf": lambda r, n, p: float(r.uniform(-0.5, 3)),
    "trajectory.qf": lambda r, n, p: _vec(r, n, -2, 2),
    "simulation.duration": lambda r, n, p: [0.5, 1.0, 0.0015, -1.0][int(r.integers(4))],
    "simulation.rate_hz": lambda r, n, p: [1000.0, 500.0, 333.3][int(r.integers(3))],
    "drift_monitor.excitation_threshold": lambda r, n, p: float(r.uniform(0, 1.5)),
    "drift_monitor.enabled": lambda r, n, p: bool(r.random() < 0.5),
    "robot.model": lambda r, n, p: ["two-link-paper", "two-link-papr"][int(r.integers(2))],
}


def _outcome(fn):
    """The normalised data and what the built run holds, or the error."""
    try:
        scn = fn()
        objs = build(scn)
    except ScenarioError as exc:
        return f"error: {exc}"
    c = objs.controller
    limit = getattr(c, "torque_limit", None)
    return (
        scn.data,
        c.describe(),
        c.model.parameters.tolist(),
        c.n_parameters,
        np.asarray(objs.plant.input_scaling).tolist(),
        None if limit is None else limit.tolist(),
    )


@pytest.mark.parametrize("name", ["paper.toml", "waypoints.toml", "real_robot.toml", "friction"])
def test_updated_is_validate_of_the_merged_dict(name):
    raw = load_scenario(EXAMPLES / (name if name != "friction" else "paper.toml")).to_dict()
    raw["simulation"].update(mode="sampled", rate_hz=1000.0, substeps=1)
    for k in ("method", "rtol", "atol", "max_evaluations"):
        raw["simulation"].pop(k, None)
    if name == "friction":  # the controller's model takes the plant's friction columns
        raw["plant"].update(viscous=[0.2, 0.1], coulomb=[0.1, 0.05])
        raw["controller"].update(friction=True, initial_parameters="zeros")
    base = validate(raw)
    n, p = base.model().dof, base.model().n_parameters
    rng = np.random.default_rng(11)
    keys = list(KEYS)
    seen = {"ok": 0, "error": 0}
    for _ in range(120):
        chosen = rng.choice(len(keys), size=int(rng.integers(1, 4)), replace=False)
        values = {keys[i]: KEYS[keys[i]](rng, n, p) for i in sorted(chosen)}
        frozen = copy.deepcopy(base.data)
        got = _outcome(lambda: base.updated(values))  # noqa: B023
        want = _outcome(lambda: validate(_merged(base.data, values)))  # noqa: B023
        assert got == want, values
        assert base.data == frozen  # the base is never changed
        seen["error" if isinstance(got, str) else "ok"] += 1
    assert min(seen.values()) > 20  # both kinds of outcome were met


def test_updated_shares_untouched_sections_and_builds_the_controller_once():
    base = load_scenario(EXAMPLES / "paper.toml")
    scn = base.updated({"controller.gamma": 2.5})
    assert scn["controller"]["gamma"] == 2.5 and base["controller"]["gamma"] != 2.5
    assert scn["trajectory"] is base["trajectory"] and scn["plant"] is base["plant"]
    assert scn.model() is base.model()
    objs = build(scn)  # the controller validation built, taken once
    again = build(scn)
    assert objs.controller is not again.controller
    assert np.array_equal(objs.controller.Gamma, again.controller.Gamma)
    assert objs.controller.describe() == again.controller.describe()
    with pytest.raises(ScenarioError, match=r"^controller.gamma: .*negative|^controller.gamma"):
        base.updated({"controller.gamma": -1.0})
    assert base.updated({}) is base
    # and their read-only copies (the Result's scenario): made once for both
    frozen = scn.frozen()
    assert frozen["trajectory"] is base.frozen()["trajectory"]
    assert frozen["controller"]["gamma"] == 2.5 and to_plain(frozen) == scn.data
    assert scn.updated({"simulation.duration": 4.0}).frozen()["plant"] is frozen["plant"]


def test_anti_windup_controller_takes_the_plant_torque_limit():
    """With anti-windup the controller holds the plant's torque limit: built anew, never the one
    validation built."""
    base = load_scenario(EXAMPLES / "paper.toml")
    aw = base.updated({"plant.torque_limit": [50.0, 50.0], "controller.anti_windup": "conditional"})
    assert build(aw).controller.torque_limit.tolist() == [50.0, 50.0]
    scn = aw.updated({"plant.torque_limit": [30.0, 40.0]})
    assert build(scn).controller.torque_limit.tolist() == [30.0, 40.0]
    assert build(validate(aw.to_dict())).controller.torque_limit.tolist() == [50.0, 50.0]


@pytest.mark.parametrize(
    "values",
    [
        {"controller.robust": {1: 0.5}},  # a key that is no string
        {"controller.gamma": np.float64(2.0), "plant.input_scaling": np.array([0.5, 0.7])},
        {"controller.robust": {2: 0.5}, "plant.noise": {3: 0.1}},  # two: plant's comes first
        {"trajectory.qf": [[[[[[[[[[[[[[[[[1.0]]]]]]]]]]]]]]]]]},  # nested too deep
        {"controller": {"law": "adaptive", "K": 5.0}},  # a whole section
        {"sensor.noise": 1.0},  # no such section
    ],
)
def test_updated_odd_values_like_validate(values):
    base = load_scenario(EXAMPLES / "paper.toml")
    assert _outcome(lambda: base.updated(values)) == _outcome(
        lambda: validate(_merged(base.data, values))
    )


def test_unchanged_sections_are_checked_once_and_each_scenario_has_its_own():
    """validate remembers the [robot], [plant] and [trajectory] tables it checked: a second
    scenario with the same tables gets the same normalised data and the same robot model, but
    tables of its own; a table checked against another robot, or a robot name that now
    stands for another factory, is checked anew."""
    from adaptarm.models import _REGISTRY, TwoLinkPlanar, register_model
    from adaptarm.scenario import core

    raw = {
        "plant": {"input_scaling": [0.6, 0.6]},
        "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 0.5},
        "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
    }
    a = validate(copy.deepcopy(raw))
    calls = []
    real = core._validate_plant
    try:
        core._validate_plant = lambda *args: calls.append(args) or real(*args)
        b = validate(copy.deepcopy(raw))
    finally:
        core._validate_plant = real
    assert calls == [] and a.data == b.data
    assert b.model() is a.model()
    for sec in ("robot", "plant", "trajectory"):
        assert b[sec] is not a[sec]
    b["plant"]["input_scaling"][0] = 99.0  # (read them, do not change them: still, no harm)
    assert validate(copy.deepcopy(raw))["plant"]["input_scaling"] == [0.6, 0.6]
    # the same [plant] against a three-joint robot: checked again
    with pytest.raises(ScenarioError, match=r"plant\.input_scaling: must have 3 entries"):
        validate({**copy.deepcopy(raw), "robot": {"model": "planar-3link"}})
    # a name registered anew: its new factory's model
    saved = _REGISTRY["two-link-paper"]
    try:
        made = []
        register_model(
            "two-link-paper", lambda: made.append(1) or TwoLinkPlanar.paper(), "the same, again"
        )
        c = validate(copy.deepcopy(raw))
        assert made == [1] and c.model() is not a.model()
    finally:
        _REGISTRY["two-link-paper"] = saved


def test_a_table_of_values_whose_text_is_not_all_of_them_is_checked_each_time():
    """A value that plain Python types do not hold (its text could stand for another) is not
    remembered: each validation checks it."""
    from adaptarm.scenario import core

    class Vague(float):
        def __repr__(self):
            return "1.0"

    raw = {
        "plant": {"input_scaling": [Vague(0.7), 0.7]},
        "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 0.5},
        "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
    }
    calls = []
    real = core._validate_plant
    try:
        core._validate_plant = lambda *args: calls.append(args) or real(*args)
        for _ in range(2):
            assert validate(copy.deepcopy(raw))["plant"]["input_scaling"] == [0.7, 0.7]
    finally:
        core._validate_plant = real
    assert len(calls) == 2


def test_with_another_section_class_every_table_is_checked(monkeypatch):
    """A tool that records what the validators take puts its own Section in place (the
    documentation's key reference does): then nothing is remembered, every table is read."""
    from adaptarm import fields
    from adaptarm.scenario import schema

    raw = {
        "plant": {"input_scaling": [0.6, 0.6]},
        "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 0.5},
        "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
    }
    validate(copy.deepcopy(raw))  # (remembered now)
    taken = []

    class Recording(fields.Section):
        def take(self, name, check, default=fields.REQUIRED):
            taken.append(self.key(name))
            return super().take(name, check, default)

    monkeypatch.setattr(schema, "Section", Recording)
    for _ in range(2):
        validate(copy.deepcopy(raw))
    for key in ("robot.model", "plant.input_scaling", "trajectory.qf"):
        assert taken.count(key) == 2
