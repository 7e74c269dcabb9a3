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

``inline_ir`` makes a second copy, the callee's IR before it is changed, and returns it; both of
Numba's callers (``InlineInlinables``, which inlines ``inline="always"`` functions, and
``InlineOverloads``) drop it. Where ``inline_ir`` is called from one of them, that copy's
blocks are the callee's own (not copied): what they drop is then made in no time. The first
copy, the one it changes, protects an IR that its caller keeps (``InlineOverloads`` inlines
one IR of an overload at every call site); ``inline_function`` (``InlineInlinables``' way in)
hands it an IR just made from the function's bytecode, which nothing else holds: there the
first copy too takes the blocks as they are, and ``inline_ir`` changes that IR itself. Called
from anywhere else, or where the sources differ from the lines below, both copies are made as
Numba makes them.
"""

from __future__ import annotations

import copy
import inspect
import sys
import threading
from typing import Any

from ._once import installer

#: the lines of ``InlineWorker.inline_ir``'s ``copy_ir`` whose effect this changes: the
#: function's copy, then a deepcopy of each of its blocks
_COPY_LINES = ("the_ir.copy()", "copy.deepcopy(the_ir.blocks[block_label])")
#: the lines of ``inline_ir`` that make its two copies: the one it changes, then the one it
#: returns first
_TWO_COPIES = ("callee_ir = copy_ir(callee_ir)", "callee_ir_original = copy_ir(callee_ir)")
#: the lines of Numba's two callers of ``inline_ir`` (through ``inline_function`` for the
#: first) that drop that returned copy
_DROPPED = (
    "_, _, _, new_blocks = \\ inline_worker.inline_function(",
    "_, _, _, new_blocks = inline_worker.inline_ir(",
)
#: the line of ``inline_function`` that makes the IR it hands to ``inline_ir``: a new one
_FRESH = "callee_ir = self.run_untyped_passes(function)"

_STATE = threading.local()


class _SharedMemoCopy:
    """Stands for the ``copy`` module inside ``numba.core.inline_closurecall``: its
    ``deepcopy`` of a block, within one copy of one IR, shares that copy's memo."""

    def __getattr__(self, name: str) -> Any:
        return getattr(copy, name)

    @staticmethod
    def deepcopy(x: Any, memo: dict[int, Any] | None = None) -> Any:
        if memo is None and getattr(_STATE, "dropped", False):
            return x  # a block of the copy that inline_ir's caller drops
        shared = getattr(_STATE, "memo", None)
        if memo is None and shared is not None:
            return copy.deepcopy(x, shared)
        return copy.deepcopy(x, memo)


def _squeezed(source: str) -> str:
    """``source`` with each run of whitespace one space (lines compared whatever their
    indentation and breaks)."""
    return " ".join(source.split())


def _dropping_callers(icc: Any) -> tuple[Any, frozenset]:
    """(the code of ``InlineWorker.inline_function``, the codes of Numba's functions that call
    ``inline_ir`` directly or through it and drop the copy it returns first): empty where
    their sources are not the ones this was written for."""
    try:
        from numba.core.typed_passes import InlineOverloads
        from numba.core.untyped_passes import InlineInlinables

        ir_source = _squeezed(inspect.getsource(icc.InlineWorker.inline_ir))
        fn_source = _squeezed(inspect.getsource(icc.InlineWorker.inline_function))
        callers = (InlineInlinables._do_work, InlineOverloads._run_inliner)
        sources = [_squeezed(inspect.getsource(f)) for f in callers]
    except (ImportError, AttributeError, OSError, TypeError):
        return None, frozenset()
    first, second = (_squeezed(line) for line in _TWO_COPIES)
    fresh = _squeezed(_FRESH)
    ok = (
        ir_source.count(first) == 1
        and ir_source.count(second) == 1
        and ir_source.index(first) < ir_source.index(second)
        and fn_source.count("self.inline_ir(") == 1
        and fresh in fn_source
        and fn_source.index(fresh) < fn_source.index("self.inline_ir(")
        and all(_squeezed(line) in src for line, src in zip(_DROPPED, sources, strict=True))
    )
    if not ok:
        return None, frozenset()
    return icc.InlineWorker.inline_function.__code__, frozenset(f.__code__ for f in callers)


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
    through, dropping = _dropping_callers(icc)

    def shared_inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
        saved = (
            getattr(_STATE, "memo", None),
            getattr(_STATE, "copies", 0),
            getattr(_STATE, "fresh", False),
            getattr(_STATE, "drops", False),
            getattr(_STATE, "dropped", False),
        )
        caller = sys._getframe(1)
        # the IR is inline_function's new one (never where through is None: no code is None)
        fresh = caller.f_code is through
        if fresh and caller.f_back is not None:
            caller = caller.f_back
        _STATE.inlining = getattr(_STATE, "inlining", 0) + 1
        _STATE.memo = None
        _STATE.copies = 0
        _STATE.fresh = fresh
        _STATE.drops = caller.f_code in dropping  # the caller drops the second copy
        _STATE.dropped = False
        try:
            return inline_ir(self, *args, **kwargs)
        finally:
            _STATE.inlining -= 1
            _STATE.memo, _STATE.copies, _STATE.fresh, _STATE.drops, _STATE.dropped = saved

    def function_ir_copy(self: Any) -> Any:
        # inline_ir's copy_ir: the function's copy, then its blocks; a new memo for each (the
        # blocks themselves for the first copy of a new IR, and for the second where the
        # caller drops it)
        if getattr(_STATE, "inlining", 0):
            _STATE.memo = {}
            _STATE.copies += 1
            n = _STATE.copies
            _STATE.dropped = (n == 1 and _STATE.fresh) or (n == 2 and _STATE.drops)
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
