"""The LLVM builder placed before a block's last instruction without a search of the block.

Numba's lowering puts the stack slot (``alloca``) of every variable and every array's fields in
the function's entry block, before its terminator: ``numba.core.cgutils.alloca_once`` goes
there through llvmlite's ``IRBuilder.goto_entry_block``, which calls
``IRBuilder.position_before(terminator)``, and that finds the terminator's place by
``block.instructions.index(terminator)``: a scan of the whole entry block. The entry block of
adaptarm's compiled loop holds some 5,000 allocas by the end of its lowering, and each new one
scans those made before it: the ``real_robot.toml`` loop's first compile makes 2,510 such
scans, 0.13-0.18 s of list search (it grows as the square of the loop's size).

:func:`install` has ``position_before`` place the builder before a block's last instruction (the
only place a terminator can be) at that index, ``len(instructions) - 1``, without the scan; any
other instruction is found as before. The builder is then where llvmlite's own search would put
it, so the same instructions are emitted in the same order (``tests/test_entry_block.py``
compares the LLVM text of functions compiled with and without it). It applies only where
llvmlite's ``position_before`` is the one it was written for (the line below); with any other
llvmlite it does nothing. ``ADAPTARM_ENTRY_BLOCK=0`` turns it off.
"""

from __future__ import annotations

import inspect
from typing import Any

from ._once import installer

#: the line of llvmlite's ``IRBuilder.position_before`` that searches the block
_SEARCH_LINE = "self._anchor = self._block.instructions.index(instr)"

#: llvmlite's own ``position_before`` (set by :func:`install`): what any instruction but a
#: block's last goes through
_searching: Any = None


def position_before(self: Any, instr: Any) -> None:
    """``IRBuilder.position_before``: the builder's block becomes ``instr``'s, its place just
    before ``instr`` (found without a search where ``instr`` is the block's last)."""
    block = instr.parent
    instructions = block.instructions
    if instructions and instructions[-1] is instr:
        self._block = block
        self._anchor = len(instructions) - 1
    else:
        _searching(self, instr)


def _install() -> bool:
    global _searching
    try:
        from llvmlite.ir import builder

        own = builder.IRBuilder.position_before
        source = inspect.getsource(own)
    except (ImportError, AttributeError, OSError, TypeError):
        return False
    if _SEARCH_LINE not in source:
        return False
    _searching = own
    position_before.__wrapped__ = own  # type: ignore[attr-defined]
    builder.IRBuilder.position_before = position_before
    return True


#: Place the builder before a block's last instruction without a search (once per process);
#: True if it is in place. ``ADAPTARM_ENTRY_BLOCK=0``: never.
install = installer("ADAPTARM_ENTRY_BLOCK", _install)
