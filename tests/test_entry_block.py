"""llvmlite's builder placed before a block's last instruction without a search
(adaptarm.jit.entry_block): the same place, the same compiled code, no scan of the entry block
for each of a function's stack slots."""

from __future__ import annotations

import inspect
import re

import numba
import numpy as np
from llvmlite import ir
from llvmlite.ir import builder as ir_builder

from adaptarm.jit import entry_block


def _own_position_before():
    # llvmlite's own method, whether or not the change is in place
    method = ir_builder.IRBuilder.position_before
    return getattr(method, "__wrapped__", method)


def test_installed_exactly_where_llvmlite_searches_the_block():
    expected = entry_block._SEARCH_LINE in inspect.getsource(_own_position_before())
    assert entry_block.install() is expected


def _block_of(n: int):
    """A function whose entry block holds ``n`` allocas, then a branch (its terminator)."""
    fn = ir.Function(ir.Module(), ir.FunctionType(ir.VoidType(), []), name="f")
    entry, body = fn.append_basic_block("entry"), fn.append_basic_block("body")
    b = ir.IRBuilder(entry)
    slots = [b.alloca(ir.DoubleType()) for _ in range(n)]
    term = b.branch(body)
    return b, entry, slots, term


def test_the_builder_is_where_llvmlites_search_puts_it():
    own = _own_position_before()
    b, entry, slots, term = _block_of(7)
    for instr in [term, slots[0], slots[3], slots[-1]]:
        own(b, instr)
        expected = (b.block, b._anchor)
        b.position_at_end(b.function.blocks[1])
        entry_block.position_before(b, instr)
        assert (b.block, b._anchor) == expected
        assert b.block is entry


def test_a_new_slot_goes_before_the_terminator_without_a_search(monkeypatch):
    if not entry_block.install():
        return  # (another llvmlite: nothing is changed, and test_installed... says so)
    searched = []
    own = entry_block._searching
    monkeypatch.setattr(entry_block, "_searching", lambda b, i: searched.append(i) or own(b, i))
    b, entry, slots, term = _block_of(50)
    b.position_at_end(b.function.blocks[1])
    with b.goto_entry_block():
        new = b.alloca(ir.IntType(64))
    assert entry.instructions[-2:] == [new, term]
    assert searched == []  # the terminator was not searched for
    b.position_before(slots[10])  # any other instruction is found by llvmlite's search
    assert searched == [slots[10]] and b._anchor == 10


def _many_slots(x, y):
    # several arrays and loops: many allocas in the entry block, and branches after it
    a = np.empty(3)
    c = np.zeros(4)
    s = 0.0
    for i in range(x.shape[0]):
        a[i % 3] = x[i]
        c[i % 4] = y[i] * a[i % 3]
        for j in range(3):
            s += a[j] * c[(i + j) % 4]
    return s + c.sum()


def _llvm_text(dispatcher) -> str:
    x = np.linspace(0.0, 1.0, 9)
    dispatcher(x, x[::-1].copy())
    (text,) = dispatcher.inspect_llvm().values()
    # the dispatcher's own number in its names, and so the length of the strings naming it
    return re.sub(r"\[\d+ x i8\]", "[_ x i8]", re.sub(r"B\d+v\d+B", "BvB", text))


def test_the_compiled_code_is_the_same_with_and_without_it(monkeypatch):
    entry_block.install()
    with_it = _llvm_text(numba.njit(_many_slots))
    monkeypatch.setattr(ir_builder.IRBuilder, "position_before", _own_position_before())
    without = _llvm_text(numba.njit(_many_slots))
    assert with_it == without
    assert with_it.count("alloca") > 10
