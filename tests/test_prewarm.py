"""A URDF robot's recursions compiled in a second process beside the loop (adaptarm.jit.prewarm):
with the argument types the loop gives them, into the cache the loop's compile reads."""

from __future__ import annotations

import os
import subprocess
import sys

import numba
import numpy as np
import pytest

pytest.importorskip("pinocchio")

from adaptarm.jit import prewarm  # noqa: E402
from adaptarm.models import get_model  # noqa: E402
from adaptarm.models import kernels_urdf as KU  # noqa: E402
from adaptarm.models import urdf_kernels as K  # noqa: E402


@numba.njit
def _as_the_loop_calls(Wn, Wnn, Psi, P, geom):
    # the loop's calls: rows of its work arrays, D a matrix of its (3, n, n) stack
    KU.mass_bias(Wn[0], Wn[1], P, geom, Wnn[0], Wn[20])
    KU.mass_matrix(Wn[0], P, geom, Wnn[0])
    KU.regressor(Wn[26], Wn[27], Wn[7], Wn[8], geom, Psi)
    return Wnn[0, 0, 0]


def _geom():
    robot = get_model("ur5")
    return robot, K.kernel_arrays(robot)


def test_the_hook_compiles_the_signatures_the_loop_calls():
    robot, geom = _geom()
    g = KU.workspace.py_func(geom)
    n, p = robot.dof, robot.n_parameters
    Wn = np.zeros((33, n))
    Wn[0] = 0.3
    _as_the_loop_calls(Wn, np.zeros((3, n, n)), np.zeros((n, p)), np.zeros(p), g)
    loop_sigs = {f: set(f.signatures) for f in (K.mass_and_bias, K.mass_matrix, K.regressor)}
    KU.prewarm(geom)
    for f, sigs in loop_sigs.items():
        assert sigs and set(f.signatures) == sigs, f.py_func.__name__  # nothing new compiled


def test_the_second_process_fills_the_cache(tmp_path, monkeypatch):
    _, geom = _geom()
    cache = tmp_path / "nb"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))  # the child's cache only
    monkeypatch.setattr(prewarm, "_STARTED", set())
    monkeypatch.setattr(prewarm, "_usable_cores", lambda: 2)
    proc = prewarm.start("adaptarm.models.kernels_urdf", geom)
    assert proc is not None
    assert proc.wait(timeout=600) == 0
    for name in ("mass_and_bias", "mass_matrix", "regressor"):
        assert list(cache.rglob(f"urdf_kernels.{name}-*.nbi")), name
    # once per kernel module and process, and never where it is turned off or has no hook
    assert prewarm.start("adaptarm.models.kernels_urdf", geom) is None
    monkeypatch.setattr(prewarm, "_STARTED", set())
    monkeypatch.setenv("ADAPTARM_PREWARM", "0")
    assert prewarm.start("adaptarm.models.kernels_urdf", geom) is None
    monkeypatch.delenv("ADAPTARM_PREWARM")
    assert prewarm.start("adaptarm.models.kernels_two_link", np.zeros(1)) is None


def test_read_only_arrays_come_back_read_only():
    _, geom = _geom()
    back = prewarm._restore(type(geom)(*(np.array(a) for a in geom)), prewarm._flags(geom))
    assert [a.flags.writeable for a in back] == [a.flags.writeable for a in geom]
    assert not all(a.flags.writeable for a in geom)


def test_a_bad_payload_exits_with_status_2():
    out = subprocess.run(
        [sys.executable, "-m", "adaptarm.jit.prewarm"],
        input=b"not a pickle",
        capture_output=True,
        env=dict(os.environ),
        timeout=120,
    )
    assert out.returncode == 2 and not out.stderr
