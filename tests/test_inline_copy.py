"""The inliner's copy of an inlined function's IR (adaptarm.jit.inline_copy): one copy of the
function's scope per copy of its IR, not one per block, and the same compiled arithmetic."""

from __future__ import annotations

import copy
import inspect

import numba
import numpy as np
import pytest
from numba.core import inline_closurecall, ir
from numba.extending import overload

from adaptarm.jit import inline_copy


@numba.njit(inline="always")
def _branchy(x, out):
    # several blocks (a loop, branches) and a handful of variables
    acc = 0.0
    for k in range(x.shape[0]):
        v = x[k]
        if v > 0.5:
            acc += v * v
        elif v < -0.5:
            acc -= 2.0 * v
        else:
            acc += v / 3.0
        out[k] = acc
    return acc


@numba.njit(inline="always")
def _twice(x, out):
    a = _branchy(x, out)
    b = _branchy(out, out)
    return a + b


def _caller(x, out):
    return _twice(x, out) + _branchy(x, out)


def test_installed_exactly_where_numba_has_the_copy_it_changes():
    source = inspect.getsource(inline_closurecall.InlineWorker.inline_ir)
    expected = all(line in source for line in inline_copy._COPY_LINES)
    assert inline_copy.install() is expected


def _scope_counter(counts):
    """A ``Scope.__deepcopy__`` that counts the scopes it copies in ``counts["scopes"]``."""
    depth = [0]

    def counted_scope_copy(self, memo):
        counts["scopes"] += depth[0] == 0  # not a scope reached from inside a scope's copy
        depth[0] += 1
        try:
            new = type(self).__new__(type(self))
            memo[id(self)] = new
            for k, v in self.__dict__.items():
                setattr(new, k, copy.deepcopy(v, memo))
            return new
        finally:
            depth[0] -= 1

    return counted_scope_copy


def _count_copies(monkeypatch, inline_ir):
    """(inlined calls, the callees' blocks, scope copies made by the IR copies themselves) of
    compiling a new function over the inlined callees with ``inline_ir`` as Numba's (called
    from a wrapper here: not from one of Numba's callers that drop its second copy)."""
    counts = {"inlines": 0, "blocks": 0, "scopes": 0}
    counted_scope_copy = _scope_counter(counts)

    def counted_inline_ir(self, caller_ir, block, i, callee_ir, *args, **kwargs):
        counts["inlines"] += 1
        counts["blocks"] += len(callee_ir.blocks)
        return inline_ir(self, caller_ir, block, i, callee_ir, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(ir.Scope, "__deepcopy__", counted_scope_copy, raising=False)
        m.setattr(inline_closurecall.InlineWorker, "inline_ir", counted_inline_ir)
        f = numba.njit(_caller)
        x = np.linspace(-1.0, 1.0, 7)
        out = np.empty(7)
        got = f(x, out)
    return counts, got, out


def test_each_inlined_copy_copies_the_scope_once(monkeypatch):
    if not inline_copy.install():
        pytest.skip("this Numba's inliner copies its IR otherwise")
    shared = inline_closurecall.InlineWorker.inline_ir
    fixed, got, out = _count_copies(monkeypatch, shared)
    numba_own, got_own, out_own = _count_copies(monkeypatch, shared.__wrapped__)
    # each inline copies the callee's IR twice (the copy it mutates and the one it returns):
    # with the shared memo its scope once per copy, with Numba's own copy once per block
    assert fixed["inlines"] == numba_own["inlines"] >= 3
    assert fixed["blocks"] == numba_own["blocks"] > 2 * fixed["inlines"]
    assert fixed["scopes"] == 2 * fixed["inlines"]
    assert numba_own["scopes"] == 2 * numba_own["blocks"]
    # the same arithmetic, bit for bit, as Numba's own inlining and as Python's
    b = _branchy.py_func
    out_py = np.empty(7)
    expect = (b(x := np.linspace(-1.0, 1.0, 7), out_py) + b(out_py, out_py)) + b(x, out_py)
    assert got == got_own == expect
    np.testing.assert_array_equal(out, out_py)
    np.testing.assert_array_equal(out_own, out_py)


def _ov_target(x):
    """A function that only an overload gives a body (inlined by Numba's InlineOverloads)."""


@overload(_ov_target, inline="always")
def _ov_impl(x):
    def impl(x):
        acc = 0.0
        for k in range(x.shape[0]):
            acc += x[k] if x[k] > 0.0 else -2.0 * x[k]
        return acc

    return impl


def _overloads_caller(x):
    return _ov_target(x) + _ov_target(x[1:])


def _scopes_copied(monkeypatch, fn, x, out=None):
    """(scope copies made compiling a new function over ``fn``, its value)."""
    counts = {"scopes": 0}
    with monkeypatch.context() as m:
        m.setattr(ir.Scope, "__deepcopy__", _scope_counter(counts), raising=False)
        got = numba.njit(fn)(x) if out is None else numba.njit(fn)(x, out)
    return counts["scopes"], got


# (Numba's SSA check warns of the overload's inlined variables, with or without adaptarm's copy)
@pytest.mark.filterwarnings("ignore::numba.core.errors.NumbaIRAssumptionWarning")
def test_no_copy_is_made_that_nothing_needs(monkeypatch):
    """Called from Numba's inliner, ``inline_ir`` copies no new IR of an ``inline="always"``
    function (it changes the one ``inline_function`` has just made) and never makes the
    second copy, which both of Numba's callers drop; an overload's IR, which Numba keeps for
    every call site, is copied once per inlining. The same arithmetic."""
    if not inline_copy.install():
        pytest.skip("this Numba's inliner copies its IR otherwise")
    through, dropping = inline_copy._dropping_callers(inline_closurecall)
    if not dropping:
        pytest.skip("this Numba's callers of inline_ir are not the ones the skip was written for")
    from numba.core.typed_passes import InlineOverloads
    from numba.core.untyped_passes import InlineInlinables

    assert dropping == {InlineInlinables._do_work.__code__, InlineOverloads._run_inliner.__code__}
    assert through is inline_closurecall.InlineWorker.inline_function.__code__
    # from a wrapper (another caller): both copies, as Numba makes them
    wrapped, got_wrapped, _ = _count_copies(monkeypatch, inline_closurecall.InlineWorker.inline_ir)
    assert wrapped["scopes"] == 2 * wrapped["inlines"] >= 6
    # from Numba's inliner itself: none
    x = np.linspace(-1.0, 1.0, 7)
    out = np.empty(7)
    scopes, got = _scopes_copied(monkeypatch, _caller, x, out)
    assert scopes == 0
    out_py = np.empty(7)
    assert got == got_wrapped == _caller(x, out_py)
    np.testing.assert_array_equal(out, out_py)
    # an overload inlined at two call sites: its kept IR copied once for each
    scopes, got = _scopes_copied(monkeypatch, _overloads_caller, x)
    assert scopes == 2
    ref = float(
        np.sum(np.where(x > 0, x, -2.0 * x)) + np.sum(np.where(x[1:] > 0, x[1:], -2.0 * x[1:]))
    )
    assert got == pytest.approx(ref, rel=1e-15)
