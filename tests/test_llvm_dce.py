"""Numba's dead LLVM instructions removed ahead of LLVM's function passes
(adaptarm.jit.llvm_dce): fewer instructions for the passes, the same compiled arithmetic."""

from __future__ import annotations

import collections
import inspect

import numba
import numpy as np
import pytest
from numba.core import codegen

from adaptarm.jit import llvm_dce

_Pair = collections.namedtuple("_Pair", "gain offset limit scale")


def _kernel(x, P, out):
    # fields of a tuple of arrays read one at a time, as the compiled loop reads its law's
    # and plant's arrays: Numba loads the whole tuple for each
    acc = 0.0
    for k in range(x.shape[0]):
        v = P.gain[k] * x[k] + P.offset[k]
        if v > P.limit[k]:
            v = P.limit[k]
        acc += v * v * P.scale
        out[k] = acc
    return acc


def _opcodes(func) -> collections.Counter:
    return collections.Counter(i.opcode for b in func.blocks for i in b.instructions)


def test_installed_exactly_where_numba_runs_its_function_passes_one_by_one():
    source = inspect.getsource(
        getattr(
            codegen.CPUCodeLibrary._optimize_functions,
            "__wrapped__",
            codegen.CPUCodeLibrary._optimize_functions,
        )
    )
    assert llvm_dce.install() is (llvm_dce._FPM_LINE in source)


def _compile(monkeypatch, *, dce: bool):
    """A new compile of ``_kernel``, with or without the removal, and the instructions of its
    functions before and after the removal (empty without it)."""
    seen: list[tuple[collections.Counter, collections.Counter]] = []
    remove = llvm_dce.remove_dead

    def counted(library, ll_module):
        funcs = [f for f in ll_module.functions if not f.is_declaration]
        before = [_opcodes(f) for f in funcs]
        n = remove(library, ll_module)
        seen.extend(zip(before, [_opcodes(f) for f in funcs], strict=True))
        return n

    optimize = codegen.CPUCodeLibrary._optimize_functions
    with monkeypatch.context() as m:
        m.setattr(llvm_dce, "remove_dead", counted)
        if not dce:
            m.setattr(codegen.CPUCodeLibrary, "_optimize_functions", optimize.__wrapped__)
        f = numba.njit(_kernel)
        rng = np.random.default_rng(3)
        x = rng.normal(size=9)
        P = _Pair(rng.normal(size=9), rng.normal(size=9), np.full(9, 0.7), 1.25)
        out = np.empty(9)
        got = f(x, P, out)
    return seen, got, out, (x, P)


def test_dead_instructions_go_and_the_arithmetic_stays(monkeypatch):
    if not llvm_dce.install():
        pytest.skip("this Numba runs its LLVM function passes otherwise")
    seen, got, out, (x, P) = _compile(monkeypatch, dce=True)
    none, got_own, out_own, _ = _compile(monkeypatch, dce=False)
    assert seen and not none
    before = sum((b for b, _ in seen), collections.Counter())
    after = sum((a for _, a in seen), collections.Counter())
    # Numba's lowering leaves dead loads and field extractions; the removal takes them, and
    # only instructions (never a store, a branch or a call: they have effects)
    assert after["load"] < before["load"]
    assert after["extractvalue"] < before["extractvalue"]
    for op in ("store", "br", "ret", "call", "fmul", "fadd", "fcmp"):
        assert after[op] == before[op], op
    assert all(after[k] <= before[k] for k in before)
    # the same arithmetic, bit for bit, as without the removal and as Python's
    out_py = np.empty(9)
    expect = _kernel(x, P, out_py)
    assert got == got_own == expect
    np.testing.assert_array_equal(out, out_own)
    np.testing.assert_array_equal(out, out_py)
