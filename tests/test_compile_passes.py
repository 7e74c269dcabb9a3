"""What Numba's passes do with adaptarm's kernels when a loop compiles over them: nothing is
left for the typed inlining of overloads, whose every inlining reruns Numba's dead-code
elimination over the whole calling function (about 1 s of the compiled loop's compile)."""

from __future__ import annotations

import numba
import numpy as np
from numba.core import typed_passes, types

from adaptarm._libm import sincos
from adaptarm.models import kernels_two_link as k2
from adaptarm.models.two_link import PAPER_PARAMETERS, two_link_dynamics
from adaptarm.trajectories import TRAJ_SINES, reference_flat


def _caller(q, qd, P, D, Cm, G, A, W, out):
    # what the loop inlines of the model and of a trajectory of sines
    k2.dynamics(q, qd, P, np.empty(0), D, Cm, G)
    k2.mass_matrix(q, P, np.empty(0), D)
    k2.coriolis_matrix(q, qd, P, np.empty(0), Cm)
    k2.gravity(q, P, np.empty(0), G)
    reference_flat(TRAJ_SINES, 0.0, q, qd, qd, A, W, 0.3, out)
    s, c = sincos(q[0])
    return s * c


def test_no_overload_is_inlined_into_the_kernels(monkeypatch):
    inlined: list[str] = []
    run = typed_passes.InlineOverloads._run_inliner

    def spy(self, state, *args, **kwargs):
        ok = run(self, state, *args, **kwargs)
        if ok:
            inlined.append(state.func_id.func_qualname)
        return ok

    monkeypatch.setattr(typed_passes.InlineOverloads, "_run_inliner", spy)
    f = numba.njit(_caller)
    q, qd = np.array([0.3, -0.7]), np.array([1.1, 0.4])
    P = np.array(PAPER_PARAMETERS)
    D, Cm, G = np.empty((2, 2)), np.empty((2, 2)), np.empty(2)
    A, W = np.full((2, 1), 0.2), np.full((2, 1), 2.0)
    out = np.empty((3, 2))
    got = f(q, qd, P, D, Cm, G, A, W, out)
    assert not inlined
    # and the compiled kernels compute what the Python ones do
    D0, C0, G0 = np.empty((2, 2)), np.empty((2, 2)), np.empty(2)
    two_link_dynamics(q, qd, P, D0, C0, G0)
    np.testing.assert_array_equal(D, D0)
    np.testing.assert_array_equal(Cm, C0)
    np.testing.assert_array_equal(G, G0)
    s, c = sincos(0.3)  # plain Python: math.sin, math.cos
    assert got == s * c


def _calls_typed(py_func, args, callee):
    """The argument types with which a new compile of ``py_func`` (not cached) types its
    calls of the dispatcher ``callee``."""
    fresh = numba.njit(py_func)
    fresh(*args)
    cres = fresh.overloads[fresh.signatures[0]]
    return [
        sig.args
        for expr, sig in cres.type_annotation.calltypes.items()
        if getattr(expr, "op", None) == "call"
        and getattr(cres.type_annotation.typemap.get(expr.func.name), "dispatcher", None) is callee
    ]


def test_constants_do_not_compile_a_kernel_once_per_value():
    # a constant argument of a kernel that is compiled as a function of its own is typed as
    # its literal value, and the kernel compiles once per value: the eigenvalue kernels pass
    # plain ints and bools to the Jacobi rotations, and the recording rule to the stack's
    # information, so each compiles once for both uses
    from adaptarm.control import kernels

    A = np.array([[2.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 3.0]]).ravel()
    jac = kernels.jacobi_rotations_jit
    plain = _calls_typed(kernels.sym_eigenvalues, (A.copy(), 0, 3), jac)
    vectors = _calls_typed(kernels.sym_eigenvectors, (A.copy(), 0, 3, np.empty(9), 0), jac)
    assert len(plain) == len(vectors) == 1
    assert plain == vectors  # one signature for both
    assert not any(isinstance(a, types.Literal) for a in plain[0])
    # the same rotations either way: the same eigenvalues, and they are A's
    ev, ev2 = A.copy(), A.copy()
    kernels.sym_eigenvalues_jit(ev, 0, 3)
    kernels.sym_eigenvectors_jit(ev2, 0, 3, np.empty(9), 0)
    np.testing.assert_array_equal(ev[::4], ev2[::4])
    np.testing.assert_allclose(np.sort(ev[::4]), np.linalg.eigvalsh(A.reshape(3, 3)), rtol=1e-12)
