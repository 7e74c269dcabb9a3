"""Engines agree: the Python sampled loop and the compiled loop give the same WHOLE Result
(every array, every metadata field, block_sizes and extra included) and the same metrics, for
every example scenario on an analytic model and a matrix of laws, robust modifications,
anti-windup, filters and models. Where the compiled loop does not apply, asking for it is a
one-line error naming the reason."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.batch import flatten_metrics
from adaptarm.control import AdaptiveController, ComputedTorqueController
from adaptarm.control.filters import ErrorFilter
from adaptarm.control.laws import (
    CompositeController,
    ConcurrentLearningController,
    PDGravityController,
    SlotineLiController,
)
from adaptarm.control.robust import BoxProjection, DeadZone, EModification, SigmaModification
from adaptarm.errors import ScenarioError
from adaptarm.jit.capability import supports
from adaptarm.models import PlanarChain, TwoLinkPlanar
from adaptarm.models.friction import WithFriction
from adaptarm.plants import AnalyticPlant
from adaptarm.scenario import CONTINUOUS_KEYS, build, build_sensor, load_scenario, read_toml
from adaptarm.simulation.compiled.engine import simulate_compiled
from adaptarm.simulation.sampled import simulate_sampled
from adaptarm.trajectories import Sines

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = 1e-12


def assert_results_agree(a, b, tol=TOL):
    """Every field of two Results: arrays to ``tol`` relative to their scale, everything else
    equal (the engine's name, in ``solver`` and in the scenario that asked for it, is the only
    entry allowed to differ)."""
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if f.name == "extra":
            assert va.keys() == vb.keys(), (va.keys(), vb.keys())
            for k in va:
                _close(va[k], vb[k], tol, f"extra[{k!r}]")
        elif f.name == "solver":
            sa, sb = _plain(va), _plain(vb)
            assert {sa.pop("engine"), sb.pop("engine")} == {"python", "compiled"}
            assert sa == sb
        elif f.name == "scenario" and va is not None:
            sa, sb = _plain(va), _plain(vb)
            sa["simulation"].pop("engine", None)
            sb["simulation"].pop("engine", None)
            assert sa == sb
        elif isinstance(va, np.ndarray):
            _close(va, vb, tol, f.name)
        else:
            assert va == vb, (f.name, va, vb)
    ma, mb = flatten_metrics(a.metrics()), flatten_metrics(b.metrics())
    assert ma.keys() == mb.keys()
    for k in ma:
        if isinstance(ma[k], str):
            assert ma[k] == mb[k], k
        else:
            _close(np.array(ma[k]), np.array(mb[k]), tol, f"metrics {k}")


def _plain(d):
    """A mutable deep copy of a Result's mapping (read-only where Results are immutable)."""
    if isinstance(d, dict):
        return {k: _plain(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_plain(v) for v in d]
    return d


def _close(x, y, tol, what):
    x, y = np.asarray(x, float), np.asarray(y, float)
    assert x.shape == y.shape, (what, x.shape, y.shape)
    assert np.array_equal(np.isnan(x), np.isnan(y)), what
    ok = ~np.isnan(x)
    scale = max(1.0, float(np.abs(y[ok]).max(initial=0.0)))
    err = float(np.abs(x[ok] - y[ok]).max(initial=0.0))
    assert err <= tol * scale, f"{what}: engines differ by {err:.3g} (scale {scale:.3g})"


# ------------------------------------------------------------------------------- examples
def _analytic_examples():
    out = []
    for path in sorted(EXAMPLES.glob("*.toml")):
        raw = read_toml(path)
        if raw.get("plant", {}).get("engine", "analytic") == "analytic":
            out.append(path)
    return out


def _short(raw, duration):
    raw = copy.deepcopy(raw)
    sim = raw.setdefault("simulation", {})
    sim.update(mode="sampled", duration=duration)
    for key in CONTINUOUS_KEYS:  # the continuous solver's keys do not apply when sampled
        sim.pop(key, None)
    sim.setdefault("rate_hz", 1000.0)
    sim["output_dt"] = min(sim.get("output_dt", 1e-3), duration / 10)
    sim["output_dt"] = round(sim["output_dt"] * sim["rate_hz"]) / sim["rate_hz"]
    change = raw.get("plant", {}).get("input_scaling_change")
    if change is not None:  # keep the change of A inside the shortened run
        change["at"] = duration / 2
        if "duration" in change:
            change["duration"] = duration / 4
    payload = raw.get("plant", {}).get("payload")
    if payload is not None:  # and the payload's attachment
        payload["at"] = duration / 2
    return raw


@pytest.mark.parametrize("path", _analytic_examples(), ids=lambda p: p.stem)
def test_example_scenarios_agree_on_every_engine(path):
    raw = _short(read_toml(path), 0.3)
    scn = load_scenario(raw)
    o = build(scn)
    reason = supports(o.plant, o.controller, build_sensor(scn))
    py = adaptarm.simulate(dict(raw, simulation=dict(raw["simulation"], engine="python")))
    assert py.solver["engine"] == "python"
    compiled = dict(raw, simulation=dict(raw["simulation"], engine="compiled"))
    if reason is None:
        assert_results_agree(adaptarm.simulate(compiled), py)
    else:
        with pytest.raises(ScenarioError, match="'compiled' does not apply here") as err:
            adaptarm.simulate(compiled)
        assert reason in str(err.value) and "\n" not in str(err.value)


def test_examples_include_the_paper():
    assert "paper" in [p.stem for p in _analytic_examples()]


# --------------------------------------------------------------------------------- matrix
PHAT0 = np.array([2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6])


def _model(name):
    base = PlanarChain.example(3) if name.startswith("planar-3") else TwoLinkPlanar.paper()
    if name.endswith("+friction"):  # friction and armature columns in plant and regressor
        return WithFriction(base, viscous=[0.3, 0.1, 0.2][: base.dof], coulomb=0.2, armature=0.05)
    return base


def _robust(kind, n, P_hat0):
    if kind == "none":
        return None
    if kind == "sigma":
        return SigmaModification(0.5)
    if kind == "e-mod":
        return EModification(0.3)
    if kind == "projection":  # a tight box, so the rate projection and the clip both act
        return BoxProjection(P_hat0 - 0.05, P_hat0 + 0.05)
    return DeadZone(np.full(n, 0.05))


def _filter(kind, n):
    if kind == "first-order":
        return ErrorFilter.first_order(5.0, n)
    return ErrorFilter.transfer_functions([[1.0, 3.0]] * n, [[1.0, 8.0, 12.0]] * n)


def _case(law, robust, windup, filt, model_name):
    model = _model(model_name)
    n, p = model.dof, model.n_parameters
    P_hat0 = PHAT0 if model_name == "two-link" else np.asarray(model.parameters) * 1.3 + 0.01
    f = _filter(filt, n)
    gains = dict(
        A_hat=np.linspace(0.9, 1.1, n),
        K=np.linspace(20.0, 8.0, n),
        Ki=4.0,
        Gamma=np.linspace(0.5, 2.0, p),
        P_hat0=P_hat0,
        filter=f,
        robust=_robust(robust, n, P_hat0),
    )
    if law == "computed-torque":
        ctrl = ComputedTorqueController(
            model, A_hat=1.0, Kp=60.0, Kv=12.0, filter=f, model_parameters=P_hat0
        )
    elif law == "pd-gravity":
        ctrl = PDGravityController(
            model,
            A_hat=np.linspace(0.9, 1.1, n),
            Kp=60.0,
            Kv=12.0,
            filter=f,
            model_parameters=P_hat0,
        )
    elif law == "slotine-li":
        ctrl = SlotineLiController(
            model,
            K=np.linspace(20.0, 8.0, n),
            Gamma=0.7,
            filter=f,
            P_hat0=ctrl_theta0(model),
            robust=gains["robust"],
        )
    elif law in ("composite", "composite-ls"):
        ctrl = CompositeController(
            model, least_squares=law == "composite-ls", kappa=5.0, lam_f=12.0, **gains
        )
    elif law == "concurrent-learning":
        ctrl = ConcurrentLearningController(
            model, kappa=5.0, lam_f=12.0, stack_size=4, record_tol=0.02, **gains
        )
    else:
        limit = np.full(n, 2.0) if windup == "conditional" else None
        ctrl = AdaptiveController(
            model,
            A_hat=np.linspace(0.9, 1.1, n),
            K=np.linspace(20.0, 8.0, n),
            Ki=4.0,
            Gamma=np.linspace(0.5, 2.0, p),
            P_hat0=P_hat0,
            filter=f,
            adapt=law == "adaptive",
            robust=_robust(robust, n, P_hat0),
            torque_limit=limit,
            anti_windup=windup,
        )
    plant = AnalyticPlant(model, np.linspace(0.6, 0.9, n))
    traj = Sines(np.full(n, 0.2), [[0.5, 0.2]] * n, [[0.4, 1.1]] * n)
    return plant, ctrl, traj


def ctrl_theta0(model):
    """theta_hat(0) of slotine-li: 1.3 times the ordinary parameters, plus 0.01."""
    from adaptarm.control.laws import ordinary_parameter_map

    return ordinary_parameter_map(model)[1] * 1.3 + 0.01


MATRIX = [
    (law, robust, windup, filt, model)
    for model in ("two-link", "planar-3", "two-link+friction", "planar-3+friction")
    for filt in ("first-order", "second-order")
    for law in ("adaptive", "non-adaptive", "computed-torque")
    for robust in (
        ("none", "sigma", "e-mod", "projection", "deadzone") if law == "adaptive" else ("none",)
    )
    for windup in (("none", "conditional") if law != "computed-torque" else ("none",))
] + [
    # the compared laws (adaptarm.control.laws): each law on both analytic models and both
    # filters (their own states follow x_f), the gradient-type ones with a robust option
    (law, robust, "none", filt, model)
    for model in ("two-link", "planar-3")
    for filt in ("first-order", "second-order")
    for law, robust in (
        ("pd-gravity", "none"),
        ("slotine-li", "none"),
        ("slotine-li", "e-mod"),
        ("composite", "none"),
        ("composite", "projection"),
        ("composite-ls", "sigma"),
        ("concurrent-learning", "none"),
        ("concurrent-learning", "deadzone"),
    )
]


@pytest.mark.parametrize(
    "law, robust, windup, filt, model", MATRIX, ids=["-".join(c) for c in MATRIX]
)
def test_option_matrix_agrees(law, robust, windup, filt, model):
    plant, ctrl, traj = _case(law, robust, windup, filt, model)
    assert supports(plant, ctrl) is None
    kw = dict(
        duration=0.3,
        rate_hz=1000.0,
        output_dt=2e-3,
        substeps=2,
        initial_q=np.full(plant.dof, 0.1),
        true_model=plant.model,
    )
    fast = simulate_compiled(plant, ctrl, traj, **kw)
    ref = simulate_sampled(plant, ctrl, traj, **kw)
    assert_results_agree(fast, ref)
    if robust == "projection":  # the box holds at every sample on both engines
        box = ctrl.robust
        assert np.all(ref.P_hat >= box.lower) and np.all(ref.P_hat <= box.upper)
        assert np.any(ref.P_hat == box.upper) or np.any(ref.P_hat == box.lower)
    if windup == "conditional":  # the limit was reached, so the rule acted
        assert np.abs(ref.tau).max() > 2.0


@pytest.mark.slow
@pytest.mark.parametrize("robust", ["none", "sigma", "e-mod", "projection", "deadzone"])
def test_long_paper_runs_agree(robust):
    """5 s of the paper's arm at 1 kHz with each robust modification and anti-windup."""
    plant, ctrl, traj = _case("adaptive", robust, "conditional", "first-order", "two-link")
    kw = dict(duration=5.0, rate_hz=1000.0, output_dt=1e-3, substeps=1, true_model=plant.model)
    assert_results_agree(
        simulate_compiled(plant, ctrl, traj, **kw),
        simulate_sampled(plant, ctrl, traj, **kw),
        tol=1e-11,
    )


def test_agreement_check_catches_a_difference():
    """The comparison is not vacuous: a changed P_hat(0) is caught."""
    plant, ctrl, traj = _case("adaptive", "none", "none", "first-order", "two-link")
    other = AdaptiveController(
        ctrl.model,
        A_hat=ctrl.A_hat,
        K=ctrl.K,
        Ki=ctrl.Ki,
        Gamma=ctrl.Gamma,
        P_hat0=ctrl.P_hat0 * (1 + 1e-9),
    )
    kw = dict(duration=0.05, rate_hz=1000.0, output_dt=1e-3, substeps=1)
    with pytest.raises(AssertionError):
        assert_results_agree(
            simulate_compiled(plant, ctrl, traj, **kw), simulate_sampled(plant, other, traj, **kw)
        )
