"""Compiled functions of their own that LLVM inlines into each caller.

A function that Numba inlines (``inline="always"``) is copied into its caller's Numba IR: it
is compiled again inside each caller, as part of it, and nothing of it can be compiled
beforehand. A function compiled on its own is compiled once, can be compiled by another
process into Numba's disk cache, and is called: its caller's code then passes its arrays
through the call, which costs the paper's loop twice its run time where the function is the
controller step. :func:`inline_into_callers` has such a function compiled on its own and
marked ``alwaysinline`` in its LLVM code: Numba links a called function's LLVM code into its
caller's module, and LLVM's inliner then puts its body in each caller before the caller's
code is optimised, so the machine code is that of the inlined function (the same
floating-point operations, in the same order: without fast-math flags LLVM reorders none).

A function so marked is left unoptimised in its own library (Numba's module-level passes,
``CPUCodeLibrary._optimize_final_module``, are skipped there; its function-level passes run):
its caller's optimisation then works on the function's code as written, with what the caller
knows (the fixed shapes of its work arrays, the loop around the call), as it works on a
function inlined into its Numba IR. Optimised beforehand on its own (vectorised for any
length, unrolled, its loops rotated), the plant's RK4 steps made the paper's loop 16-29 %
slower and ``real_robot.toml``'s 10-15 %. It is never run on its own (only its callers'
copies are: :func:`adaptarm.control.compiled.controller_step_for` gives the step compiled to
be called).

Numba's own ``forceinline`` option marks a function so too, but every function compiled from
inside it inherits the option (the concurrent-learning law's recording rule, its eigenvalue
searches...), and LLVM then inlines all of them into the loop: a first compile 1.5 times
longer. Here only the functions named are marked, where Numba declares them
(``numba.core.base.BaseContext.declare_function``). :func:`available` says whether the change
is in place (Numba's ``declare_function`` being the one it was written for); where it is not,
a caller inlines the function into its Numba IR instead (:func:`options`).
"""

from __future__ import annotations

import hashlib
import inspect
from typing import Any

from ._once import installer

#: (module, qualified name) of the functions marked, and the symbols of their compiled
#: definitions (the names Numba gives each compile of one)
_MARKED: set[tuple[str, str]] = set()
_SYMBOLS: set[str] = set()

#: the digests (sha1 of the source, first 16 hex digits) of Numba's ``declare_function`` this
#: was written for (0.68)
_KNOWN = {"caf773c280639f24"}


def _digest(obj: Any) -> str:
    return hashlib.sha1(inspect.getsource(obj).encode()).hexdigest()[:16]


def _install() -> bool:
    try:
        from numba.core import base

        own = base.BaseContext.declare_function
        if _digest(own) not in _KNOWN:
            return False
    except (ImportError, AttributeError, OSError, TypeError):
        return False

    def declare_function(self: Any, module: Any, fndesc: Any) -> Any:
        fn = own(self, module, fndesc)
        if (fndesc.modname, fndesc.qualname) in _MARKED:
            fn.attributes.add("alwaysinline")
            fn.attributes.discard("noinline")
            fn.attributes.discard("optnone")
            _SYMBOLS.add(fndesc.mangled_name)
        return fn

    declare_function.__wrapped__ = own  # type: ignore[attr-defined]
    base.BaseContext.declare_function = declare_function
    try:
        from llvmlite import binding as ll
        from numba.core import codegen

        lib_cls = codegen.CPUCodeLibrary
        own_opt = lib_cls._optimize_final_module
    except (ImportError, AttributeError):  # (marked, and optimised beforehand as before)
        return True

    def optimize_final_module(self: Any) -> Any:
        # a marked function's own library defines it with external linkage; a caller's holds
        # a linked copy (linkonce_odr), optimised with the caller
        for fn in self._final_module.functions:
            if fn.name in _SYMBOLS and not fn.is_declaration and fn.linkage == ll.Linkage.external:
                return None
        return own_opt(self)

    optimize_final_module.__wrapped__ = own_opt  # type: ignore[attr-defined]
    lib_cls._optimize_final_module = optimize_final_module
    return True


#: whether compiled functions can be marked for LLVM's inliner here (once per process)
available = installer("ADAPTARM_LLVM_INLINE", _install)


def options(own: bool = True) -> dict[str, Any]:
    """The ``njit`` options of a function that :func:`inline_into_callers` marks: none where it
    is compiled on its own (``own``) and the marking is available, else ``inline="always"``
    (inlined into its callers' Numba IR)."""
    return {} if own and available() else {"inline": "always"}


def inline_into_callers(dispatcher: Any) -> Any:
    """Mark the compiled function ``dispatcher`` (compiled with :func:`options`) for LLVM's
    inliner in every caller; returns it."""
    if available():
        func = dispatcher.py_func
        _MARKED.add((func.__module__, func.__qualname__))
    return dispatcher
