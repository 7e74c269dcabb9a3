"""One copy of the scope per inlined function in Numba's inliner (half the loop's compile time).

Numba inlines a function declared ``inline="always"`` by copying its IR into the caller
(``numba.core.inline_closurecall.InlineWorker.inline_ir``). It copies the IR block by block,
each block with a ``copy.deepcopy`` of its own, and every block refers to the function's scope,
which holds every variable of the function: the scope is so copied once per block, and an
inlined call costs (blocks x variables). adaptarm's compiled loop inlines its kernels several
levels deep (the plant into RK4 into the loop, the law into the step into the loop), and the
scopes grow with each level: on the paper's arm the copies were 28 s of a 60 s cold compile.

:func:`install` makes the block copies of one copy of one function's IR share their memo, so
that its scope is copied once and its blocks share the copy, as the blocks of the original
share the original. Nothing else changes: the same statements are copied, in the same order,
into the same IR (a test checks that the compiled loop's Results are bit-identical with and
without it). It applies only where Numba's source is the one it was written for (the copy
line below, in ``inline_ir``, and the module's ``copy`` global); with any other Numba it does
nothing, and compiling is as slow as it was. ``ADAPTARM_INLINE_COPY=0`` turns it off.
"""

from __future__ import annotations

import copy
import inspect
import threading
from typing import Any

from ._once import installer

#: the lines of ``InlineWorker.inline_ir``'s ``copy_ir`` whose effect this changes: the
#: function's copy, then a deepcopy of each of its blocks
_COPY_LINES = ("the_ir.copy()", "copy.deepcopy(the_ir.blocks[block_label])")

_STATE = threading.local()


class _SharedMemoCopy:
    """Stands for the ``copy`` module inside ``numba.core.inline_closurecall``: its
    ``deepcopy`` of a block, within one copy of one IR, shares that copy's memo."""

    def __getattr__(self, name: str) -> Any:
        return getattr(copy, name)

    @staticmethod
    def deepcopy(x: Any, memo: dict[int, Any] | None = None) -> Any:
        shared = getattr(_STATE, "memo", None)
        if memo is None and shared is not None:
            return copy.deepcopy(x, shared)
        return copy.deepcopy(x, memo)


def _install() -> bool:
    try:
        from numba.core import inline_closurecall as icc
        from numba.core import ir

        worker = icc.InlineWorker
        source = inspect.getsource(worker.inline_ir)
        ir_copy = ir.FunctionIR.copy
    except (ImportError, AttributeError, OSError, TypeError):
        return False
    if not all(line in source for line in _COPY_LINES) or getattr(icc, "copy", None) is not copy:
        return False
    inline_ir = worker.inline_ir

    def shared_inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
        saved = getattr(_STATE, "memo", None)
        _STATE.inlining = getattr(_STATE, "inlining", 0) + 1
        _STATE.memo = None
        try:
            return inline_ir(self, *args, **kwargs)
        finally:
            _STATE.inlining -= 1
            _STATE.memo = saved

    def function_ir_copy(self: Any) -> Any:
        # inline_ir's copy_ir: the function's copy, then its blocks; a new memo for each
        if getattr(_STATE, "inlining", 0):
            _STATE.memo = {}
        return ir_copy(self)

    shared_inline_ir.__wrapped__ = inline_ir  # type: ignore[attr-defined]
    function_ir_copy.__wrapped__ = ir_copy  # type: ignore[attr-defined]
    worker.inline_ir = shared_inline_ir
    ir.FunctionIR.copy = function_ir_copy
    icc.copy = _SharedMemoCopy()
    return True


#: Install the shared-memo copy into Numba's inliner (once per process); True if it is in place.
#: ``ADAPTARM_INLINE_COPY=0``: never.
install = installer("ADAPTARM_INLINE_COPY", _install)
