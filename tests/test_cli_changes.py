"""``adaptarm run``: metrics before and after each change of the plant with the recovery time
(compare's definitions), and a timeseries.csv with z, P_hat, the truth and the target."""

import json
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.cli import main
from adaptarm.commands._outputs import change_metrics, changes_of, write_run
from adaptarm.scenario import read_toml

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"
PAYLOAD = "plant.payload={ at = 2.0, mass = 1.5, com = [1.2, 0.0, 0.0] }"


def _run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _csv(folder):
    path = Path(folder) / "timeseries.csv"
    header = path.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, k] for k, name in enumerate(header)}


def _cols(ts, stem, count):
    return np.column_stack([ts[f"{stem}_{j}"] for j in range(1, count + 1)])


@pytest.fixture(scope="module")
def two_changes():
    """The paper's arm with a payload at 1 s and a step of a_1 (0.6 -> 0.3) at 2 s."""
    raw = read_toml(PAPER)
    raw["simulation"].update(duration=3.0, output_dt=0.005)
    raw["plant"]["payload"] = {"at": 1.0, "mass": 1.5, "com": [1.2, 0.0, 0.0]}
    raw["plant"]["input_scaling_change"] = {"kind": "step", "at": 2.0, "to": [0.3, 0.6]}
    return adaptarm.simulate(raw)


def test_timeseries_holds_z_a_the_truth_and_the_target_piecewise(two_changes, tmp_path):
    res = two_changes
    write_run(tmp_path, res, plots=False)
    ts = _csv(tmp_path)
    n, p = res.dof, res.n_parameters
    np.testing.assert_allclose(_cols(ts, "z", n), res.z, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_cols(ts, "P_hat", p), res.P_hat, rtol=1e-9, atol=1e-12)
    t = ts["t"]
    A = _cols(ts, "a", n)
    assert np.all(A[t < 2.0] == [0.6, 0.6]) and np.all(A[t >= 2.0] == [0.3, 0.6])
    P, target = _cols(ts, "P_true", p), _cols(ts, "P_target", p)
    model = adaptarm.load_scenario(res.scenario).model()
    A_hat = np.asarray(res.input_scaling_estimate)
    P_after = np.asarray(res.true_parameters_after)
    before, mid, after = t < 1.0, (t >= 1.0) & (t < 2.0), t >= 2.0
    assert before.any() and mid.any() and after.any()
    np.testing.assert_allclose(P[before], np.broadcast_to(res.true_parameters, P[before].shape))
    np.testing.assert_allclose(P[~before], np.broadcast_to(P_after, P[~before].shape))
    for rows, truth, a in (
        (before, res.true_parameters, [0.6, 0.6]),
        (mid, P_after, [0.6, 0.6]),
        (after, P_after, [0.3, 0.6]),
    ):
        expected = truth * model.block_scaling(A_hat / np.asarray(a))  # M(A_hat A^-1) P
        np.testing.assert_allclose(
            target[rows], np.broadcast_to(expected, target[rows].shape), rtol=1e-9
        )
    from adaptarm.compare import _target_at_end

    np.testing.assert_allclose(res.target_parameters_series()[-1], _target_at_end(res))


def test_changes_are_found_in_time_order_and_merged_when_simultaneous():
    plant = {"payload": {"at": 3.0}, "input_scaling_change": {"kind": "ramp", "at": 1.0}}
    assert changes_of({"plant": plant}) == [("input scaling ramp", 1.0), ("payload", 3.0)]
    plant["payload"]["at"] = 1.0
    assert changes_of({"plant": plant}) == [("payload, input scaling ramp", 1.0)]
    assert changes_of({"plant": {"payload": None}}) == []


def test_windows_split_at_each_change(two_changes):
    res = two_changes
    out = change_metrics(res)
    assert [(c["change"], c["at"]) for c in out] == [("payload", 1.0), ("input scaling step", 2.0)]
    assert out[0]["before"] == {**out[0]["before"], "from": 0.0, "to": 1.0}
    assert out[0]["after"] == out[1]["before"] and out[1]["after"]["to"] == pytest.approx(3.0)
    enorm = np.linalg.norm(res.e, axis=1)
    for w, last in ((out[0]["before"], False), (out[1]["before"], False), (out[1]["after"], True)):
        upto = res.t <= w["to"] + 1e-9 if last else res.t < w["to"] - 1e-9
        inside = (res.t >= w["from"] - 1e-9) & upto
        assert w["max_error"] == pytest.approx(enorm[inside].max(), rel=1e-12)
        assert w["rms_error"] == pytest.approx(np.sqrt(np.mean(enorm[inside] ** 2)), rel=1e-9)
        last = np.flatnonzero(inside)[-1]
        target = res.target_parameters_series()[last]
        assert w["parameter_error"] == pytest.approx(
            np.linalg.norm(res.P_hat[last] - target), rel=1e-9
        )


def test_run_reports_metrics_before_and_after_a_payload_and_the_recovery_time(tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = _run_cli(capsys, "run", PAPER, "--set", PAYLOAD, "--out", out, "--no-plots")
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["recovery_threshold"] == 0.02 and m["units"]["recovery_threshold"] == "rad"
    (c,) = m["changes"]
    assert c["change"] == "payload" and c["at"] == 2.0 and c["recovery"] == "recovered"
    ts = _csv(out)
    t, enorm = ts["t"], np.linalg.norm(_cols(ts, "e", 2), axis=1)
    before = t < 2.0
    assert c["before"]["rms_error"] == pytest.approx(np.sqrt(np.mean(enorm[before] ** 2)), rel=1e-6)
    assert c["after"]["max_error"] == pytest.approx(enorm[~before].max(), rel=1e-6)
    last = np.flatnonzero(before)[-1]
    assert c["before"]["parameter_error"] == pytest.approx(
        np.linalg.norm(_cols(ts, "P_hat", 8)[last] - _cols(ts, "P_target", 8)[last]), rel=1e-6
    )
    # the recovery time: |e| stays below 0.02 rad from 2 s + recovery_time on, not just before
    rt = c["recovery_time"]
    assert rt > 0
    assert np.all(enorm[t >= 2.0 + rt - 1e-9] < 0.02)
    assert enorm[(t < 2.0 + rt - 1e-9) & (t >= 2.0)][-1] >= 0.02
    html = (out / "report.html").read_text()
    assert "Before and after each change" in html and "recovery time" in html
    assert f'data-window="after" data-key="max_error">{c["after"]["max_error"]:.6g}<' in html
    # a looser bound: recovered sooner
    loose = tmp_path / "loose"
    code, _, err = _run_cli(
        capsys,
        "run",
        PAPER,
        "--set",
        PAYLOAD,
        "--out",
        loose,
        "--no-plots",
        "--recovery-threshold",
        "0.04",
    )
    assert code == 0, err
    m2 = json.loads((loose / "metrics.json").read_text())
    assert m2["changes"][0]["recovery_time"] < rt and m2["recovery_threshold"] == 0.04
    assert m2["changes"][0]["before"] == c["before"]


def test_recovery_never_when_the_error_is_above_the_bound_at_the_end(two_changes):
    (c1, c2) = change_metrics(two_changes, threshold=1e-9)
    assert c1["recovery"] == c2["recovery"] == "never"
    assert c1["recovery_time"] is None and c2["recovery_time"] is None


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_bad_recovery_threshold_is_one_line(tmp_path, capsys, value):
    code, _, err = _run_cli(
        capsys, "run", PAPER, "--recovery-threshold", value, "--out", tmp_path / "o"
    )
    assert code == 2 and err.strip().startswith(
        "adaptarm: error: --recovery-threshold must be positive and finite"
    )
