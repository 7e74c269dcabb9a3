"""Property-based test of the scenario loader: whatever a user (or a program) hands
``load_scenario``, it returns a Scenario or raises one adaptarm error of one line; never another
exception. The inputs are the paper's scenario (examples/paper.toml) with values mutated into
huge, NaN, negative, wrong-typed, nested or NumPy values, keys added or made non-strings, and
whole sections replaced."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import adaptarm
from adaptarm.errors import AdaptarmError
from adaptarm.scenario import read_toml

PAPER = read_toml(Path(__file__).parents[1] / "examples" / "paper.toml")
#: keys of every section that the mutations may add (real keys of other modes and laws too)
KEYS = {
    "robot": ["model", "urdf", "locked_joints", "base_parameters"],
    "plant": [
        "input_scaling",
        "initial_q",
        "initial_qd",
        "engine",
        "viscous",
        "coulomb",
        "armature",
        "noise",
        "encoder_counts",
        "velocity",
        "delay_samples",
        "torque_limit",
        "disturbance",
        "input_scaling_change",
    ],
    "controller": [
        "law",
        "K",
        "Ki",
        "gamma",
        "Kp",
        "Kv",
        "filter",
        "initial_parameters",
        "initial_parameter_scale",
        "input_scaling_estimate",
        "robust",
        "anti_windup",
        "friction",
        "model_parameters",
    ],
    "trajectory": ["kind", "q0", "qf", "tf", "offset", "amplitude", "frequency"],
    "simulation": [
        "duration",
        "output_dt",
        "mode",
        "rate_hz",
        "substeps",
        "engine",
        "method",
        "rtol",
        "atol",
        "max_evaluations",
        "max_wall_s",
    ],
    "drift_monitor": ["enabled", "tolerance", "expected_ratio", "nominal_parameters"],
}

numbers = st.one_of(
    st.sampled_from(
        [
            0,
            0.0,
            -0.0,
            1,
            -1,
            2,
            1e-320,
            1e-300,
            1e300,
            1e308,
            -1e308,
            math.inf,
            -math.inf,
            math.nan,
            10**400,
            -(10**400),
            2**63,
            0.5,
            1e7,
            1e12,
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
)
numpy_values = st.one_of(
    numbers.map(
        lambda x: np.float64(x) if isinstance(x, float) else np.int64(max(min(x, 2**62), -(2**62)))
    ),
    st.sampled_from(
        [
            np.float32(0.5),
            np.float16(2.0),
            np.int8(3),
            np.uint64(7),
            np.bool_(True),
            np.complex128(1 + 1j),
            np.array(2.0),
            np.array([1.0, 2.0]),
            np.array([[1.0, 0.0], [0.0, 1.0]]),
            np.array([np.nan, 1.0]),
            np.array(["a", "b"]),
            np.zeros((2, 2, 2)),
            np.array([], dtype=float),
            np.str_("sampled"),
            np.array([1 + 2j, 1.0]),
        ]
    ),
)
scalars = st.one_of(
    numbers,
    numpy_values,
    st.booleans(),
    st.none(),
    st.text(max_size=12),
    st.sampled_from(
        [
            "",
            "nan",
            "1e308",
            "continuous",
            "sampled",
            "RK45",
            "two-link-paper",
            "adaptive",
            "computed-torque",
            "sines",
            "zeros",
            "/",
            ".",
            "\x00",
            "é",
        ]
    ),
    st.binary(max_size=4),
    st.just(1 + 2j),
)
keys = st.one_of(
    st.text(max_size=8),
    st.integers(),
    st.none(),
    st.just((1, 2)),
    st.just(np.str_("K")),
    st.floats(allow_nan=True),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.tuples(inner, inner),
        st.dictionaries(keys, inner, max_size=3),
        st.dictionaries(
            st.sampled_from(
                [
                    "kind",
                    "lambda",
                    "num",
                    "den",
                    "position",
                    "velocity",
                    "seed",
                    "sigma",
                    "width",
                    "lower",
                    "upper",
                    "amplitude",
                    "frequency",
                    "at",
                    "to",
                    "duration",
                    "enabled",
                ]
            ),
            inner,
            max_size=3,
        ),
    ),
    max_leaves=12,
)


@st.composite
def mutations(draw):
    """(path, value) changes to apply to a copy of the paper's scenario."""
    out = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(
            st.sampled_from(["value", "value", "value", "element", "section", "key", "top"])
        )
        section = draw(st.sampled_from(sorted(KEYS)))
        if kind == "section":
            out.append(((section,), draw(values)))
        elif kind == "top":
            out.append(((draw(keys),), draw(values)))
        elif kind == "key":
            out.append(((section, draw(keys)), draw(values)))
        else:
            key = draw(st.sampled_from(KEYS[section]))
            if kind == "element":
                out.append(((section, key, draw(st.integers(0, 9))), draw(values)))
            else:
                out.append(((section, key), draw(values)))
    return out


def _apply(changes):
    d = copy.deepcopy(PAPER)
    for path, value in changes:
        target = d
        for k in path[:-1]:
            if not isinstance(target, dict) or not isinstance(target.get(k), dict):
                if isinstance(target, dict):
                    target[k] = {}
                else:
                    break
            target = target[k]
        else:
            last = path[-1]
            if isinstance(last, int) and len(path) == 3:  # an element of a list value
                seq = target.get(path[1]) if isinstance(target, dict) else None
                if isinstance(seq, list) and seq:
                    seq[last % len(seq)] = value
                continue
            if isinstance(target, dict):
                target[last] = value
    return d


def _check(d):
    try:
        scn = adaptarm.load_scenario(d)
    except AdaptarmError as exc:
        text = str(exc)
        assert text and "\n" not in text and "\r" not in text, repr(text)
        return
    # a valid scenario: its normalised form holds plain values and validates to itself
    again = adaptarm.load_scenario(scn.to_dict())
    assert again.to_dict() == scn.to_dict()


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutations())
def test_load_scenario_returns_a_scenario_or_a_one_line_error(changes):
    _check(_apply(changes))


def _deep(depth):
    v = [1.0]
    for _ in range(depth):
        v = [v]
    return v


@pytest.mark.parametrize(
    "d",
    [
        {1: {}},
        {"controller": {None: 1}},
        {"controller": {"K": {2.0: 1}}},
        {"simulation": {"duration": np.float32(2.0), "output_dt": np.int64(1)}},
        {"controller": {"K": np.array([[20.0, 0.0], [0.0, 20.0]]), "gamma": np.float64(0.5)}},
        {"plant": {"input_scaling": np.array([np.nan, 1.0])}},
        {"controller": {"K": _deep(40)}},
    ],
)
def test_known_hard_inputs(d):
    base = _apply([])
    for sec, vals in d.items():
        if isinstance(base.get(sec), dict) and isinstance(vals, dict):
            base[sec].update(vals)
        else:
            base[sec] = vals
    _check(base)
