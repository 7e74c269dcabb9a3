"""``sincos``: sin x and cos x in one call, in plain Python and in compiled kernels alike.

The model kernels need sin q_i and cos q_i of the same angle. Under Numba, :func:`sincos` is
one call of the C library's ``sincos`` (the same routines as ``sin`` and ``cos``, one range
reduction for both), which is what a C compiler makes of the pair; in plain Python it is
``math.sin`` and ``math.cos``.

It is typed and lowered as a builtin of Numba's (``type_callable``, ``lower_builtin``), not
inlined as an overload: a function that inlines an overload has Numba's typed inlining pass
rerun its dead-code elimination over the whole function, about 1 s of the compiled loop's
compile.
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import lower_builtin, type_callable


def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x)."""
    return math.sin(x), math.cos(x)


@type_callable(sincos)
def _sincos_typer(context):
    def typer(x):
        if isinstance(x, (types.Float, types.Integer)):
            return types.UniTuple(types.float64, 2)
        return None

    return typer


@lower_builtin(sincos, types.Float)
@lower_builtin(sincos, types.Integer)
def _sincos_lowering(context, builder, signature, args):
    """The C library's ``void sincos(double x, double *s, double *c)`` on float(x)."""
    dbl = ir.DoubleType()
    fnty = ir.FunctionType(ir.VoidType(), [dbl, dbl.as_pointer(), dbl.as_pointer()])
    fn = cgutils.get_or_insert_function(builder.module, fnty, "sincos")
    s = cgutils.alloca_once(builder, dbl)
    c = cgutils.alloca_once(builder, dbl)
    arg = context.cast(builder, args[0], signature.args[0], types.float64)
    builder.call(fn, [arg, s, c])
    return context.make_tuple(builder, signature.return_type, [builder.load(s), builder.load(c)])


__all__ = ["sincos"]
