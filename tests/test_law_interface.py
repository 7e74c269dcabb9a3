"""The Law interface's further declarations (a law's own regressor point, regressor probes,
a free-size last state part) and the built-in laws declared through it: a law of one's own
written with them reproduces the built-in law with the same equations, in every engine."""

from __future__ import annotations

import inspect
import re
import textwrap

import numpy as np
import pytest

import adaptarm
from adaptarm.control import _step
from adaptarm.control.adaptive import AdaptiveController
from adaptarm.control.catalogue import BUILTIN_LAW_SETS, BUILTIN_LAWS, CATALOGUE
from adaptarm.control.law import (
    BuiltinLaw,
    Law,
    LawError,
    _groups,
    check_declaration,
    law_class,
    slot_module,
    slot_source,
)
from adaptarm.models import get_model

#: PD plus gravity written as a law of one's own: G_nom(q) from one regressor probe at
#: (q, 0, 0, 0) (the built-in evaluates Psi itself there); computed torque with its own
#: regressor point (q, q', q', a)
LAWS = """
from adaptarm.control import Key, Law


class ProbedGravity(Law):
    name = "probed-gravity"
    keys = {"Kp": Key.gain("n"), "Kv": Key.gain("n")}
    probes = 1

    @staticmethod
    def probe_points(q, points):
        n = q.shape[0]
        for i in range(n):
            points[0, 0, i] = q[i]
            points[0, 1, i] = 0.0
            points[0, 2, i] = 0.0
            points[0, 3, i] = 0.0
        return 0.0

    @staticmethod
    def output_rate(e, ed, r, P_hat, probes, C, tau, dz, dP_hat):
        n = e.shape[0]
        p = P_hat.shape[0]
        for i in range(n):
            acc = 0.0
            for j in range(p):
                acc += probes[0, i, j] * P_hat[j]
            for j in range(n):
                acc += C.Kp[i, j] * e[j] + C.Kv[i, j] * ed[j]
            tau[i] = C.A_hat_inv[i] * acc
            dz[i] = r[i]
        for j in range(p):
            dP_hat[j] = 0.0


class OwnPointTorque(Law):
    name = "own-point-torque"
    keys = {"Kp": Key.gain("n"), "Kv": Key.gain("n")}

    @staticmethod
    def regressor_point(qd, e, ed, qdd_d, C, a):
        n = e.shape[0]
        for i in range(n):
            s_v = 0.0
            s_p = 0.0
            for j in range(n):
                s_v += C.Kv[i, j] * ed[j]
                s_p += C.Kp[i, j] * e[j]
            a[i] = qdd_d[i] + s_v + s_p
        return qd, qd, a

    @staticmethod
    def output_rate(Psi, r, P_hat, C, tau, dz, dP_hat):
        n = Psi.shape[0]
        p = Psi.shape[1]
        for i in range(n):
            acc = 0.0
            for j in range(p):
                acc += Psi[i, j] * P_hat[j]
            tau[i] = C.A_hat_inv[i] * acc
            dz[i] = r[i]
        for j in range(p):
            dP_hat[j] = 0.0
"""

P_TRUE = get_model("two-link-paper").parameters


@pytest.fixture(scope="module")
def law_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("laws") / "own_laws.py"
    path.write_text(LAWS)
    return path


def _scenario(law, engine, **ctrl):
    return {
        "robot": {"model": "two-link-paper"},
        "plant": {"input_scaling": [0.7, 1.4]},
        "controller": {
            "law": law,
            "Kp": [60.0, 40.0],
            "Kv": [15.0, 12.0],
            "input_scaling_estimate": [1.0, 1.0],
            **ctrl,
        },
        "trajectory": {"kind": "cubic", "q0": [0.0, 0.0], "qf": [1.0, 2.0], "tf": 1.0},
        "simulation": {"duration": 1.0, "mode": "sampled", "rate_hz": 1000.0, "engine": engine},
    }


@pytest.mark.parametrize("engine", ["python", "compiled"])
@pytest.mark.parametrize(
    "own, builtin, extra",
    [
        ("ProbedGravity", "pd-gravity", {"initial_parameters": list(P_TRUE)}),
        ("OwnPointTorque", "computed-torque", {"initial_parameters": list(P_TRUE)}),
    ],
)
def test_an_own_law_with_probes_or_its_own_point_is_the_built_in_law(
    law_file, engine, own, builtin, extra
):
    """The probe's Psi(q, 0, 0, 0) (or the law's own point) gives the very torques of the
    built-in law with the same equations, run by run and in both sampled engines."""
    mine = adaptarm.simulate(_scenario(f"{law_file}:{own}", engine, **extra))
    ref = adaptarm.simulate(_scenario(builtin, engine, model_parameters=list(P_TRUE)))
    assert np.isfinite(ref.tau).all() and np.abs(ref.q).max() > 0.1
    np.testing.assert_allclose(mine.tau, ref.tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mine.q, ref.q, rtol=1e-12, atol=1e-12)


def test_a_probed_law_in_a_batch_gives_each_run_alone(law_file):
    from adaptarm.batch import run_batch

    scns = [
        _scenario(f"{law_file}:ProbedGravity", "compiled", initial_parameters=list(s * P_TRUE))
        for s in (0.8, 1.0, 1.3)
    ]
    rows = run_batch(scns, parallel=False)
    assert [r["engine"] for r in rows] == ["compiled"] * 3
    for scn, row in zip(scns, rows, strict=True):
        m = adaptarm.simulate(scn).metrics()
        assert row["rms_error_1"] == pytest.approx(m["rms_error"][0], rel=1e-12)
    assert rows[0]["rms_error_1"] != rows[2]["rms_error_1"]


def test_the_built_in_laws_are_laws_of_the_interface():
    """Every built-in law is a Law whose declaration checks, compiled together in one slot
    whose branches are the laws with distinct functions (Slotine-Li runs the paper's law's
    function, concurrent learning composite's)."""
    names = {cls.name for cls in BUILTIN_LAWS}
    assert set(CATALOGUE) - {"non-adaptive"} == names
    for cls in BUILTIN_LAWS:
        assert issubclass(cls, BuiltinLaw) and issubclass(cls, Law)
        check_declaration(cls)
        assert law_class(f"{cls.__module__}:{cls.__qualname__}") is cls
    groups = _groups(BUILTIN_LAWS)
    assert [codes for codes, _ in groups] == [(0,), (1,), (2,), (3, 4)]
    src = slot_source(BUILTIN_LAWS)
    # in each of law_point, law_probes and law_rate: three conditions (one of two codes), the
    # paper's law the last branch
    assert src.count("C.law ==") == 3 * 4 and src.count("    else:") == 3


def test_the_built_in_laws_that_probe_compile_in_a_loop_of_their_own():
    """The built-in laws are two law sets, each its own slot and loop: the laws that probe
    (composite adaptation, concurrent learning) and the others, the paper's law first (the
    default branch; None's set); a run compiles its own set's branches only."""
    from adaptarm.control.compiled import law_slot, step_module
    from adaptarm.control.laws import CompositeController, ConcurrentLearningController
    from adaptarm.models.kernels import kernels_for
    from adaptarm.simulation.compiled.engine import loop_module

    tracking, probing = BUILTIN_LAW_SETS
    assert set(tracking) | set(probing) == set(BUILTIN_LAWS) and not set(tracking) & set(probing)
    assert tracking[0] is AdaptiveController and not any(cls.probes for cls in tracking)
    assert set(probing) == {CompositeController, ConcurrentLearningController}
    for cls in BUILTIN_LAWS:
        assert cls.law_set() == (probing if cls.probes else tracking)
    assert law_slot(None) == law_slot(AdaptiveController) == (slot_module(tracking).__name__, "")
    name, tag = law_slot(ConcurrentLearningController)
    assert name == slot_module(probing).__name__ and tag
    assert slot_module(tracking).PROBES is False and slot_module(probing).PROBES is True
    # the two sets' loops and steps differ
    ks = kernels_for(get_model("two-link-paper"))
    assert [codes for codes, _ in _groups(tracking)] == [(0,), (1,), (2,)]
    assert [codes for codes, _ in _groups(probing)] == [(3, 4)]
    assert "C.law ==" not in slot_source(probing)  # (one branch: no choice to make)
    loops = {loop_module(ks, cls).__name__ for cls in BUILTIN_LAWS}
    steps = {step_module(ks, announce=False, law=cls).__name__ for cls in BUILTIN_LAWS}
    assert len(loops) == len(steps) == 2
    # each set's generated files are a family of their own: neither removes the other's
    from adaptarm.jit.binding import cache_dir

    for name in (slot_module(tracking).__name__, slot_module(probing).__name__, *loops, *steps):
        assert (cache_dir() / f"{name}.py").is_file(), name


def test_the_step_template_names_no_law():
    """The controller's step template calls the law slot only: no built-in law's code or
    kernel appears in it."""
    body = inspect.getsource(_step.controller_step)
    for name in ("LAW_", "adaptive_law", "computed_torque", "pd_gravity", "prediction_law"):
        assert name not in body
    assert "law_rate(" in body and "law_point(" in body


_RATE = "@staticmethod\ndef output_rate(tau):\n    pass\n"


@pytest.mark.parametrize(
    "body, message",
    [
        ("probes = 2\n" + _RATE, "a law with probes writes their points in probe_points"),
        (
            "parts = {'a1': ..., 'b1': 'n'}\n" + _RATE,
            "part 'a1': only the last part may be of free size",
        ),
        (
            "@staticmethod\ndef regressor_point(qd, C, b):\n    return qd, qd, qd\n" + _RATE,
            "regressor_point takes 'b', which adaptarm does not give",
        ),
        (
            "@staticmethod\ndef output_rate(tau, probe_step):\n    pass\n",
            "output_rate takes 'probe_step', which adaptarm does not give",
        ),
    ],
)
def test_a_wrong_declaration_is_one_line(tmp_path, body, message):
    f = tmp_path / "bad.py"
    f.write_text(
        "from adaptarm.control import Law\n\n\nclass Bad(Law):\n    name = 'bad'\n"
        + textwrap.indent(body, "    ")
    )
    with pytest.raises(LawError, match=re.escape(message)) as exc:
        law_class(f"{f}:Bad")
    assert "\n" not in str(exc.value) and "bad.py" in str(exc.value)
