"""The Python API takes the scenario's names, and a scenario that leaves out a key whose
default changes the law hears it once."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import adaptarm
from adaptarm import cli
from adaptarm.control import (
    AdaptiveController,
    CompositeController,
    ComputedTorqueController,
    SlotineLiController,
)
from adaptarm.control.filters import ErrorFilter
from adaptarm.errors import DefaultWarning, ModelError
from adaptarm.models import get_model

P0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])
MODEL = get_model("two-link-paper")


def _same(a, b):
    A, B = a.arrays(), b.arrays()
    for name in A._fields:
        np.testing.assert_array_equal(np.asarray(getattr(A, name)), np.asarray(getattr(B, name)))
    np.testing.assert_array_equal(a.initial_state(), b.initial_state())


def test_controllers_take_the_scenarios_names():
    _same(
        AdaptiveController(
            MODEL,
            K=20.0,
            Ki=5.0,
            gamma=[0.5] * 8,
            initial_parameters=P0,
            input_scaling_estimate=[1.0, 2.0],
            filter={"lambda": 4.0},
        ),
        AdaptiveController(
            MODEL,
            K=20.0,
            Ki=5.0,
            Gamma=[0.5] * 8,
            P_hat0=P0,
            A_hat=[1.0, 2.0],
            filter=ErrorFilter.first_order(4.0, 2),
        ),
    )
    _same(
        CompositeController(
            MODEL, K=20.0, gamma=2.0, prediction_filter=4.0, prediction_gain=3.0, least_squares=True
        ),
        CompositeController(MODEL, K=20.0, Gamma=2.0, lam_f=4.0, kappa=3.0, least_squares=True),
    )
    _same(
        ComputedTorqueController(MODEL, Kp=30.0, Kv=10.0, input_scaling_estimate=0.8),
        ComputedTorqueController(MODEL, Kp=30.0, Kv=10.0, A_hat=0.8),
    )
    _same(
        SlotineLiController(MODEL, K=10.0, gamma=0.5), SlotineLiController(MODEL, K=10.0, Gamma=0.5)
    )


def test_both_names_of_one_keyword_is_one_error():
    with pytest.raises(ModelError, match="give gamma or Gamma, not both"):
        AdaptiveController(MODEL, K=20.0, gamma=1.0, Gamma=2.0)
    with pytest.raises(ModelError, match="filter table takes lambda, or num and den"):
        AdaptiveController(MODEL, K=20.0, filter={"lamda": 5.0})


def test_the_filter_infers_its_joints_where_it_can():
    assert ErrorFilter.first_order([5.0, 6.0, 7.0]).dof == 3
    with pytest.raises(ModelError, match="give dof for a single lambda"):
        ErrorFilter.first_order(5.0)
    assert AdaptiveController(MODEL, K=20.0, filter={"lambda": 3.0}).filter.dof == 2


def test_the_real_time_controller_takes_the_scenarios_names():
    from adaptarm.realtime import Controller
    from adaptarm.trajectories import Cubic

    traj = Cubic([0.0, 0.0], [1.0, 2.0], 1.0)
    a = Controller(
        MODEL,
        traj,
        K=20.0,
        Ki=5.0,
        gamma=0.5,
        initial_parameters=P0,
        input_scaling_estimate=[1.0, 1.2],
        filter={"lambda": 5.0},
    )
    b = Controller(MODEL, traj, K=20.0, Ki=5.0, Gamma=0.5, P_hat0=P0, A_hat=[1.0, 1.2])
    q, qd = np.array([0.01, -0.02]), np.array([0.1, 0.0])
    np.testing.assert_array_equal(a.step(0.0, q, qd), b.step(0.0, q, qd))


SCN = {
    "plant": {"input_scaling": [0.6, 0.6]},
    "controller": {"K": 20.0},
    "trajectory": {"qf": [1.0, 2.0], "tf": 1.0},
    "simulation": {"duration": 0.1},
}


def test_a_left_out_default_that_changes_the_law_is_said_once():
    with pytest.warns(DefaultWarning) as got:
        scn = adaptarm.load_scenario(SCN)
    assert len(got) == 1
    text = str(got[0].message)
    assert "Ki = 0 (no integral action)" in text and "gamma = 1" in text
    assert "initial_parameters = 0" in text
    # the validated scenario has every key: it never says it again
    with warnings.catch_warnings():
        warnings.simplefilter("error", DefaultWarning)
        adaptarm.load_scenario(scn.to_dict())
        scn.updated({"controller.K": 10.0})
        full = {
            **SCN,
            "controller": {"K": 20.0, "Ki": 0.0, "gamma": 1.0, "initial_parameter_scale": 0.5},
        }
        adaptarm.load_scenario(full)
        # computed torque takes none of those keys
        adaptarm.load_scenario(
            {**SCN, "controller": {"law": "computed-torque", "Kp": 30.0, "Kv": 10.0}}
        )


def test_a_bad_scenario_gets_its_error_and_no_warning(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[controller]\nK = 20.0\ngama = 1.0\n[trajectory]\nqf = [1.0, 2.0]\ntf = 1.0\n")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "adaptarm: error: controller.gama: unknown key (did you mean 'gamma'?)"
    ]


def test_the_command_line_says_the_default_in_one_line(tmp_path, capsys):
    path = tmp_path / "ok.toml"
    path.write_text(
        "[controller]\nK = 20.0\ngamma = 0.5\ninitial_parameter_scale = 0.5\n"
        "[trajectory]\nqf = [1.0, 2.0]\ntf = 1.0\n[simulation]\nduration = 0.05\n"
    )
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "adaptarm: warning: controller: not given, so by default Ki = 0 (no integral action)"
    ]
