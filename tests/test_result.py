"""A Result is immutable all the way down (arrays that cannot be made writable again, read-only
mappings), and everything that reads one still works: metrics, columns, JSON writers, rerunning
its scenario, pickling, the drift monitor."""

import copy
import dataclasses
import json
import pickle

import numpy as np
import pytest

import adaptarm
from adaptarm.commands._outputs import write_run
from adaptarm.simulation.result import FrozenDict, frozen_array, to_plain

SCENARIO = {
    "controller": {"K": [20.0, 20.0], "Ki": [5.0, 5.0], "gamma": 5.0},
    "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {"duration": 0.2},
    "drift_monitor": {"tolerance": 0.2},
}


@pytest.fixture(scope="module")
def res():
    return adaptarm.simulate(SCENARIO)


def _arrays(res):
    out = {
        f.name: getattr(res, f.name)
        for f in dataclasses.fields(res)
        if isinstance(getattr(res, f.name), np.ndarray)
    }
    out.update({f"extra.{k}": v for k, v in res.extra.items()})
    return out


def test_arrays_cannot_be_made_writable_again(res):
    arrays = _arrays(res)
    assert {"q", "tau", "P_hat", "V", "extra.drift_ratio"} <= set(arrays)
    for a in arrays.values():
        with pytest.raises(ValueError):
            a[...] = 0.0
        with pytest.raises(ValueError):
            a.setflags(write=True)
        base = a.base
        while isinstance(base, np.ndarray):  # nor any array it is a view of
            with pytest.raises(ValueError):
                base.setflags(write=True)
            base = base.base


def test_mappings_are_read_only_all_the_way_down(res):
    for name in ("scenario", "controller", "solver", "extra"):
        m = getattr(res, name)
        assert isinstance(m, dict) and isinstance(m, FrozenDict)
        for change in (
            lambda m: m.__setitem__("new", 1),
            lambda m: m.pop(next(iter(m))),
            lambda m: m.update(new=1),
            m.clear,
            lambda m: m.setdefault("new", 1),
            lambda m: m.__delitem__(next(iter(m))),
        ):
            with pytest.raises(TypeError):
                change(m)
    ctrl = res.scenario["controller"]
    with pytest.raises(TypeError):
        ctrl["K"] = [1.0, 1.0]
    assert isinstance(ctrl["K"], tuple) and isinstance(res.controller["K"], tuple)
    assert isinstance(res.parameter_names, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.q = np.zeros(3)
    plain = to_plain(res.scenario)  # a mutable copy on request
    plain["controller"]["K"][0] = 1.0
    assert type(plain) is dict and res.scenario["controller"]["K"][0] == 20.0


def test_a_result_does_not_alias_the_arrays_it_was_made_from(res):
    q = np.array(res.q)
    r = dataclasses.replace(res, q=q)
    q[:] = 99.0
    np.testing.assert_array_equal(r.q, res.q)
    # an already frozen array is not copied again (the drift monitor replaces results)
    r2 = dataclasses.replace(res, extra=dict(res.extra))
    assert r2.q is res.q and r2.extra["drift_ratio"] is res.extra["drift_ratio"]
    assert frozen_array(res.tau) is res.tau


def test_with_extra_is_replace_with_a_new_frozen_extra(res):
    new = np.arange(3.0)
    r = res.with_extra({**res.extra, "new": new})
    assert type(r) is type(res) and r.q is res.q and r.scenario is res.scenario
    assert r.extra["drift_ratio"] is res.extra["drift_ratio"] and "new" not in res.extra
    new[:] = -1.0  # copied, and frozen
    np.testing.assert_array_equal(r.extra["new"], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError):
        r.extra["new"].setflags(write=True)
    with pytest.raises(TypeError):
        r.extra["x"] = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.q = np.zeros(3)
    assert r.metrics() == res.metrics()


def test_readers_of_a_result_still_work(res, tmp_path):
    assert res.metrics()["controller"] == "adaptive"
    header, table = res.columns()
    assert table.shape == (res.t.size, len(header))
    assert "drift_flagged" in res.extra  # attach_drift_monitor ran
    json.dumps(res.scenario)
    json.dumps(res.controller)
    write_run(tmp_path, res, plots=False)
    written = json.loads((tmp_path / "scenario.json").read_text())
    assert written == json.loads(json.dumps(to_plain(res.scenario)))
    again = adaptarm.simulate(res.scenario)  # reruns unchanged from the record
    np.testing.assert_array_equal(again.tau, res.tau)
    for other in (pickle.loads(pickle.dumps(res)), copy.deepcopy(res), copy.copy(res)):
        np.testing.assert_array_equal(other.P_hat, res.P_hat)
        assert other.scenario == res.scenario and isinstance(other.scenario, FrozenDict)
        with pytest.raises(ValueError):
            other.q.setflags(write=True)
        with pytest.raises(TypeError):
            other.extra["x"] = 1


def test_a_scenario_is_frozen_once_and_the_copy_is_its_data():
    from pathlib import Path

    from adaptarm.scenario import load_scenario

    scn = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "paper.toml")
    f = scn.frozen()
    assert scn.frozen() is f and to_plain(f) == scn.data
    with pytest.raises(TypeError):
        f["controller"]["gamma"] = 1.0
    back = pickle.loads(pickle.dumps(scn))  # made again, not pickled
    assert "frozen" not in back._cache and to_plain(back.frozen()) == scn.data


def test_a_scenario_names_its_motion_once_and_by_its_trajectory():
    import json
    from pathlib import Path

    from adaptarm.scenario import load_scenario

    scn = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "paper.toml")
    key = scn.motion_key()
    assert scn.motion_key() is key
    assert key == json.dumps(scn.data["trajectory"], sort_keys=True, default=str)
    other = scn.updated({"trajectory.qf": [1.0, 1.5]})
    assert other.motion_key() != key
    assert pickle.loads(pickle.dumps(scn)).motion_key() == key


def test_scenarios_with_equal_tables_share_their_read_only_copies(monkeypatch):
    """Two dict scenarios that differ in one controller key: the tables validated once
    ([robot], [plant], [trajectory], [simulation], [drift_monitor]) are frozen once and their
    read-only copies shared, each scenario's frozen copy is still its own data, its data its
    own to change, and the memory check of [simulation] is made for each scenario."""
    from pathlib import Path

    from adaptarm import scenario
    from adaptarm.errors import ScenarioError
    from adaptarm.scenario import load_scenario, schema
    from adaptarm.simulation.result import freeze

    raw = scenario.read_toml(Path(__file__).resolve().parents[1] / "examples" / "paper.toml")
    raw["controller"]["K"] = [20.0, 20.0]
    one = load_scenario(copy.deepcopy(raw))
    raw["controller"]["K"] = [21.0, 20.0]
    two = load_scenario(copy.deepcopy(raw))
    f1, f2 = one.frozen(), two.frozen()
    for sec in ("robot", "plant", "trajectory", "simulation", "drift_monitor"):
        assert f1[sec] is f2[sec], sec
    assert f1["controller"] != f2["controller"]
    for scn, f in ((one, f1), (two, f2)):
        assert to_plain(f) == scn.data and f == freeze(scn.data)
    assert one.motion_key() is two.motion_key()
    one.data["plant"]["initial_q"] = [9.0, 9.0]  # a scenario's data is its own
    assert two.data["plant"]["initial_q"] != [9.0, 9.0]
    assert load_scenario(copy.deepcopy(raw))["plant"] == two["plant"]
    # a remembered [simulation] table is still weighed against the memory free now
    monkeypatch.setattr(schema, "SMALL_OUTPUT_BYTES", 0)
    monkeypatch.setattr(scenario, "available_memory", lambda: 0)
    with pytest.raises(ScenarioError, match="need about"):
        load_scenario(copy.deepcopy(raw))


def test_freeze_keeps_values_and_nesting():
    from adaptarm.simulation.result import freeze

    value = {
        "law": "adaptive",
        "K": [[20.0, 0.0], [0.0, 20]],
        "gamma": [1.0, 2.0],
        "flag": True,
        "robust": {"kind": "sigma", "sigma": 0.1, "rows": (1, [2, 3])},
        "none": None,
        "arr": np.arange(3.0),
    }
    f = freeze(value)
    assert f["K"] == ((20.0, 0.0), (0.0, 20)) and f["gamma"] == (1.0, 2.0)
    assert f["robust"]["rows"] == (1, (2, 3)) and f["flag"] is True and f["none"] is None
    assert not f["arr"].flags.writeable and freeze(f) is f
    with pytest.raises(TypeError):
        f["robust"]["kind"] = "e-mod"
    assert to_plain(f)["K"] == [[20.0, 0.0], [0.0, 20]]


def test_a_subclass_of_result_freezes_its_own_array_fields(res):
    @dataclasses.dataclass(frozen=True)
    class Tagged(type(res)):
        marks: np.ndarray | None = None

    fields = {f.name: getattr(res, f.name) for f in dataclasses.fields(res)}
    t = Tagged(**fields, marks=np.arange(4.0))
    assert not t.marks.flags.writeable
    with pytest.raises(ValueError):
        t.marks.setflags(write=True)
    assert not t.q.flags.writeable and t.controller == res.controller
