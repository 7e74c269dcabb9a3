"""adaptarm's changes to how Numba and llvmlite compile, put in place together.

Each makes a first compile faster and leaves what is compiled as it was; each has its module,
its switch and its test: :mod:`~adaptarm.jit.inline_copy` (``ADAPTARM_INLINE_COPY``),
:mod:`~adaptarm.jit.ir_analyses` (``ADAPTARM_IR_ANALYSES``), :mod:`~adaptarm.jit.flags_key`
(``ADAPTARM_FLAGS_KEY``), :mod:`~adaptarm.jit.llvm_dce` (``ADAPTARM_LLVM_DCE``) and
:mod:`~adaptarm.jit.entry_block` (``ADAPTARM_ENTRY_BLOCK``).
"""

from __future__ import annotations

import threading


def install() -> None:
    """Put every change in place (once per process; each where its switch is not ``0`` and the
    installed Numba or llvmlite is the one it was written for). Called at the first compile of
    a process that imports adaptarm's generated code (:func:`install_before_compiling`) and by
    the second process of :mod:`adaptarm.jit.prewarm` before it compiles."""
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


_HOOK_LOCK = threading.Lock()
_HOOKED: list[bool] = []


def install_before_compiling() -> None:
    """Have :func:`install` run when Numba first compiles in this process (its
    ``compiler.compile_extra``, which every compile of a function that no disk cache holds
    goes through), not before: a run whose functions all load from Numba's disk cache does not
    put the changes in place (some 90 ms of each warm process, checking the sources of the
    Numba functions they change). Once per process."""
    with _HOOK_LOCK:
        if _HOOKED:
            return
        _HOOKED.append(True)
        try:
            from numba.core import compiler
        except ImportError:  # pragma: no cover - Numba is a dependency
            return
        numba_compile = compiler.compile_extra

        def compile_extra(*args, **kwargs):
            install()  # (once: each change's installer answers at once after its first call)
            if compiler.compile_extra is compile_extra:
                compiler.compile_extra = numba_compile
            return numba_compile(*args, **kwargs)

        compiler.compile_extra = compile_extra
