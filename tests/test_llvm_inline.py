"""The controller step and the plant's RK4 steps compiled on their own and inlined by LLVM
(adaptarm.jit.llvm_inline): only the functions named are marked, the loop's code calls
neither, and the Results are those of both inlined into the loop's Numba IR."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numba
import pytest

from adaptarm.jit import llvm_inline


def test_installed_exactly_where_numbas_declare_function_is_the_one_written_for():
    from numba.core import base

    own = base.BaseContext.declare_function
    own = getattr(own, "__wrapped__", own)
    assert llvm_inline.available() is (llvm_inline._digest(own) in llvm_inline._KNOWN)
    assert llvm_inline.options(own=False) == {"inline": "always"}
    assert llvm_inline.options() == ({} if llvm_inline.available() else {"inline": "always"})


def _marked(x):
    return x * 2.0 + 1.0


def _unmarked(x):
    return x * 3.0 - 1.0


def _defined_with_alwaysinline(dispatcher, name: str) -> bool:
    """Whether the LLVM definition of the function ``name`` in ``dispatcher``'s code carries
    ``alwaysinline`` (in its attribute group)."""
    (text,) = dispatcher.inspect_llvm().values()
    groups = {}
    for line in text.splitlines():
        if line.startswith("attributes #"):
            key, _, attrs = line.partition(" = ")
            groups[key.split()[1]] = attrs
    for line in text.splitlines():
        if line.startswith("define") and name in line.split("(")[0]:
            tags = [t for t in line.split(")")[-1].split() if t.startswith("#")]
            return any("alwaysinline" in groups.get(t, "") for t in tags) or (
                "alwaysinline" in line
            )
    raise AssertionError(f"no definition of {name}")


def test_only_the_functions_named_are_marked():
    if not llvm_inline.available():
        pytest.skip("another Numba: the step is inlined into the loop's Numba IR instead")
    marked = numba.njit(_marked)
    llvm_inline.inline_into_callers(marked)
    unmarked = numba.njit(_unmarked)
    marked(1.0)
    unmarked(1.0)
    assert _defined_with_alwaysinline(marked, "_marked")
    assert not _defined_with_alwaysinline(unmarked, "_unmarked")


_LOOP_CODE = """
import json, sys, hashlib
import adaptarm
from adaptarm.scenario import read_toml
scn = read_toml(sys.argv[1])
scn["simulation"].update(engine="compiled", duration=1.0)
scn["plant"]["input_scaling_change"]["at"] = 0.5
res = adaptarm.simulate(scn)
loop = [m for n, m in sys.modules.items() if n.startswith("adaptarm_loop")][0]
(text,) = loop.sample_loop.inspect_llvm().values()
calls = {name: sum(name in line for line in text.splitlines() if " call " in line)
         for name in ("controller_step", "rk4_hold")}
digest = hashlib.sha256(b"".join(getattr(res, f).tobytes() for f in
                                 ("q", "qd", "tau", "P_hat", "z", "V", "e", "r"))).hexdigest()
print(json.dumps({"calls": calls, "own": loop._OWN_STEP, "digest": digest}))
"""


def _loop_run(tmp_path, **env):
    toml = os.path.join(os.path.dirname(__file__), "..", "examples", "real_robot.toml")
    out = subprocess.run(
        [sys.executable, "-c", _LOOP_CODE, toml],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(
            os.environ,
            ADAPTARM_CACHE_DIR=str(tmp_path / "c"),
            NUMBA_CACHE_DIR=str(tmp_path / "nb"),
            ADAPTARM_PREWARM="0",
            **env,
        ),
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_loop_calls_no_step_and_its_results_are_those_of_the_step_inlined_by_numba(tmp_path):
    own = _loop_run(tmp_path / "own")
    inlined = _loop_run(tmp_path / "inlined", ADAPTARM_LLVM_INLINE="0")
    assert not inlined["own"]
    if not llvm_inline.available():
        pytest.skip("another Numba: the step is inlined into the loop's Numba IR instead")
    # LLVM put the bodies of the controller step and the plant's RK4 steps into the loop
    assert own["own"] and own["calls"] == {"controller_step": 0, "rk4_hold": 0}
    assert own["digest"] == inlined["digest"]  # the same arithmetic, bit for bit
