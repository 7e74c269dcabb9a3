"""Guards against runs that cannot mean anything: divergence, runaway solvers, numbers beyond
float range, gains outside Theorem 3.1, impossible URDF inertias. Each is a one-line error."""

import copy

import numpy as np
import pytest

import adaptarm
from adaptarm.cli import main
from adaptarm.control.filters import ErrorFilter
from adaptarm.errors import ModelError, ScenarioError, SimulationError
from adaptarm.paper import paper_scenarios

BASE = paper_scenarios()["adaptive"].to_dict()


def _scn(**sections):
    d = copy.deepcopy(BASE)
    for sec, vals in sections.items():
        d[sec].update(vals)
    return d


def test_diverging_sampled_loop_is_a_simulation_error():
    d = _scn(simulation={"duration": 2.0, "output_dt": 0.1, "mode": "sampled", "rate_hz": 10.0})
    with pytest.raises(SimulationError, match="diverged"):
        adaptarm.simulate(d)


def test_runaway_continuous_solver_stops_at_its_budget():
    d = _scn(controller={"gamma": 1e12}, simulation={"duration": 0.05, "max_evaluations": 20000})
    with pytest.raises(SimulationError, match="right-hand-side evaluations"):
        adaptarm.simulate(d)


def test_diverging_run_from_the_command_line_is_one_line(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(
        adaptarm.paper.paper_scenario_path().read_text()
        .replace("duration = 5.0", 'duration = 2.0\nmode = "sampled"\nrate_hz = 10.0')
        .replace("output_dt = 0.001", "output_dt = 0.1")
    )
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "diverged" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "sections, message",
    [
        ({"simulation": {"duration": 10**400}}, "simulation.duration: must be finite"),
        ({"controller": {"K": [10**400, 1.0]}}, "controller.K[0]: must be finite"),
        ({"simulation": {"mode": "sampled", "substeps": 10**6}}, "simulation.substeps: must be at most"),
        ({"simulation": {"mode": "sampled", "rate_hz": 1e12, "duration": 1.0}}, "samples is over the limit"),
        ({"simulation": {"mode": "sampled", "output_dt": 0.0025}}, "whole number of sample periods"),
        ({"simulation": {"mode": "sampled", "duration": 0.05, "output_dt": 0.003}}, "whole number of output"),
        ({"simulation": {"rtol": 10.0}}, "simulation.rtol: must be below 1"),
    ],
)
def test_out_of_range_numbers_are_scenario_errors(sections, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        adaptarm.load_scenario(_scn(**sections))


def test_gamma_coupling_rows_is_rejected():
    G = 0.5 * np.eye(8)
    G[0, 5] = G[5, 0] = 0.1  # P1 (row 1) with P6 (row 2)
    with pytest.raises(ScenarioError, match="controller.gamma: couples the parameter blocks of rows 1 and 2"):
        adaptarm.load_scenario(_scn(controller={"gamma": G.tolist()}))
    G = 0.5 * np.eye(8)
    G[0, 1] = G[1, 0] = 0.1  # within row 1: allowed
    adaptarm.load_scenario(_scn(controller={"gamma": G.tolist()}))


def test_lyapunov_undefined_for_full_Ki_with_unequal_scaling():
    d = _scn(plant={"input_scaling": [0.4, 1.6]}, controller={"Ki": [[40.0, 30.0], [30.0, 40.0]]},
             simulation={"duration": 0.2})
    res = adaptarm.simulate(d)
    assert np.all(np.isnan(res.V))
    d["plant"]["input_scaling"] = [0.6, 0.6]  # A A_hat^-1 = 0.6 I: symmetric again
    assert np.all(np.isfinite(adaptarm.simulate(d).V))


def test_filter_high_frequency_gain_checked_relatively():
    with pytest.raises(ModelError, match="high-frequency gain"):
        ErrorFilter.transfer_functions([[1e-9]], [[2e-9, 1e-8]])
    f = ErrorFilter.transfer_functions([[1e-9]], [[1e-9, 5e-9]])  # = 1/(s + 5)
    np.testing.assert_allclose(f.c, [5.0])


TWO_LINK_URDF = """<robot name="r">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.0"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="{m2}"/><origin xyz="0.5 0 0"/>
    <inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
</robot>
"""


@pytest.mark.parametrize("m2, i, message", [(-1.0, 0.1, "mass -1"), (1.0, -0.5, "impossible inertia")])
def test_impossible_urdf_inertias_are_rejected(tmp_path, m2, i, message):
    from adaptarm.models import from_urdf

    p = tmp_path / "r.urdf"
    p.write_text(TWO_LINK_URDF.format(m2=m2, i=i))
    with pytest.raises(ModelError, match=message):
        from_urdf(str(p))
    p.write_text(TWO_LINK_URDF.format(m2=1.0, i=0.1))
    assert from_urdf(str(p)).dof == 2


def test_duplicate_locked_joint_is_rejected():
    from adaptarm.models import from_urdf
    from adaptarm.models.robots import urdf_path

    with pytest.raises(ModelError, match="listed twice"):
        from_urdf(urdf_path("panda"), locked_joints=["panda_finger_joint1", "panda_finger_joint1"])
