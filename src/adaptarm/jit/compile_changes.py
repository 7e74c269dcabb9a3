"""adaptarm's changes to how Numba and llvmlite compile, put in place together.

Each makes a first compile faster and leaves what is compiled as it was; each has its module,
its switch and its test: :mod:`~adaptarm.jit.inline_copy` (``ADAPTARM_INLINE_COPY``),
:mod:`~adaptarm.jit.ir_analyses` (``ADAPTARM_IR_ANALYSES``), :mod:`~adaptarm.jit.flags_key`
(``ADAPTARM_FLAGS_KEY``), :mod:`~adaptarm.jit.llvm_dce` (``ADAPTARM_LLVM_DCE``) and
:mod:`~adaptarm.jit.entry_block` (``ADAPTARM_ENTRY_BLOCK``).
"""

from __future__ import annotations


def install() -> None:
    """Put every change in place (once per process; each where its switch is not ``0`` and the
    installed Numba or llvmlite is the one it was written for). Called before adaptarm's
    generated code compiles, in the run's process and in the second process of
    :mod:`adaptarm.jit.prewarm`."""
    from .entry_block import install as entry_block
    from .flags_key import install as flags_key
    from .inline_copy import install as inline_copy
    from .ir_analyses import install as ir_analyses
    from .llvm_dce import install as llvm_dce

    inline_copy()
    ir_analyses()
    flags_key()
    llvm_dce()
    entry_block()
