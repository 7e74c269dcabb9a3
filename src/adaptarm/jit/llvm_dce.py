"""Numba's dead LLVM instructions removed before LLVM's function passes (a third of their time).

Numba lowers each IR statement on its own: reading a variable loads it from its stack slot,
taking a field of a tuple loads the whole tuple, and a variable's end of life loads it to drop
its reference even when it holds none. Many of those loads, and the address computations and
field extractions that feed them, are never used. In the LLVM code of
``examples/real_robot.toml``'s compiled loop, 3,750 of its 9,147 loads, 1,638 of its 7,001
address computations and 1,824 of its 3,286 field extractions are dead. LLVM's function passes
begin with SROA (scalar replacement of aggregates), which visits every use of every stack
slot, dead or not: on that function, 1.6 s of the function passes' 2.6 s.

:func:`install` has every function that Numba optimises pass first through LLVM's dead code
elimination, which takes a few milliseconds and removes exactly the instructions that have no
use and no effect. The passes after it then see the same live code, and they produce the same
arithmetic: without fast-math flags (Numba sets none) LLVM's passes keep every floating-point
operation as written, so the Results are the same bit for bit (the machine code can differ in
the order and registers of its instructions; ``benchmarks/result_hashes.py``
compares every Result with a table written without it; ``tests/test_llvm_dce.py`` compares a
compiled kernel's results and its dead-instruction count with and without). The function
passes of that loop take 1.7 s instead of 2.6 s.

It applies where Numba runs LLVM's new pass manager, in the form it was written for (Numba
0.62 and later, whose ``CPUCodeLibrary._optimize_functions`` runs one pass manager per function
from ``_codegen._function_pass_manager()``); with an older Numba it does nothing.
``ADAPTARM_LLVM_DCE=0`` turns it off.
"""

from __future__ import annotations

import inspect
from typing import Any

from ._once import installer

#: the line of Numba's ``CPUCodeLibrary._optimize_functions`` that this runs ahead of: one
#: pass manager of LLVM's new pass manager per function
_FPM_LINE = "fpm, pb = self._codegen._function_pass_manager()"


def remove_dead(library: Any, ll_module: Any) -> int:
    """Run LLVM's dead code elimination over every function defined in ``ll_module`` (an
    ``llvmlite.binding.ModuleRef`` of the Numba code library ``library``); returns how many
    functions it ran over."""
    import llvmlite.binding as llvm

    pb = llvm.create_pass_builder(
        library._codegen._tm, llvm.create_pipeline_tuning_options(speed_level=0)
    )
    done = 0
    for func in ll_module.functions:
        if func.is_declaration:
            continue
        fpm = pb.getFunctionPassManager()
        fpm.add_dead_code_elimination_pass()
        fpm.run(func, pb)
        done += 1
    return done


def _install() -> bool:
    try:
        import llvmlite.binding as llvm
        from numba.core import codegen

        library = codegen.CPUCodeLibrary
        optimize = library._optimize_functions
        source = inspect.getsource(optimize)
        fpm_type = llvm.FunctionPassManager
    except (ImportError, AttributeError, OSError, TypeError):
        return False
    if _FPM_LINE not in source or not hasattr(fpm_type, "add_dead_code_elimination_pass"):
        return False
    if not hasattr(llvm, "create_pass_builder"):
        return False

    def optimize_functions(self: Any, ll_module: Any) -> Any:
        remove_dead(self, ll_module)
        return optimize(self, ll_module)

    optimize_functions.__wrapped__ = optimize  # type: ignore[attr-defined]
    library._optimize_functions = optimize_functions
    return True


#: Put the dead-instruction removal ahead of Numba's LLVM function passes (once per process);
#: True if it is in place. ``ADAPTARM_LLVM_DCE=0``: never.
install = installer("ADAPTARM_LLVM_DCE", _install)
