"""adaptarm's compiler changes (adaptarm.jit.compile_changes) are put in place when Numba first
compiles in a process, not in a run whose functions all load from Numba's disk cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = """
import json, sys
import adaptarm
from adaptarm.jit import entry_block, flags_key, inline_copy, ir_analyses, llvm_dce
changes = (entry_block, flags_key, inline_copy, ir_analyses, llvm_dce)
from adaptarm.scenario import read_toml
scn = read_toml(sys.argv[1])
scn["simulation"] = {"mode": "sampled", "engine": "compiled", "duration": 0.004,
                     "rate_hz": 1000.0, "substeps": 1, "output_dt": 0.001}
res = adaptarm.simulate(scn)
after_run = [c.install.ran() for c in changes]
import numba
numba.njit(lambda x: x + 1)(1)  # (not cached: compiles here)
after_compile = [c.install.ran() for c in changes]
print(json.dumps([res.solver["engine"], after_run, after_compile]))
"""


def _run() -> list:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    proc = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ROOT / "examples" / "paper.toml")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_changes_are_put_in_place_at_the_first_compile_only():
    _run()  # (fills the caches this process's run loads, where it has not been run before)
    engine, after_run, after_compile = _run()
    assert engine == "compiled"
    assert after_run == [False] * 5  # every function loaded from the disk cache
    assert after_compile == [True] * 5
