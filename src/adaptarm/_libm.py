"""``sincos``: sin x and cos x in one call, in plain Python and in compiled kernels alike.

The model kernels need sin q_i and cos q_i of the same angle. Under Numba, :func:`sincos` is
one call of the C library's ``sincos`` (the same routines as ``sin`` and ``cos``, one range
reduction for both), which is what a C compiler makes of the pair; in plain Python it is
``math.sin`` and ``math.cos``.
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload


def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x)."""
    return math.sin(x), math.cos(x)


@intrinsic
def _sincos(typingctx, x):
    """The C library's ``void sincos(double x, double *s, double *c)``."""
    if not isinstance(x, types.Float):
        return None
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [dbl, dbl.as_pointer(), dbl.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "sincos")
        s = cgutils.alloca_once(builder, dbl)
        c = cgutils.alloca_once(builder, dbl)
        arg = context.cast(builder, args[0], signature.args[0], types.float64)
        builder.call(fn, [arg, s, c])
        return context.make_tuple(
            builder, signature.return_type, [builder.load(s), builder.load(c)]
        )

    return sig, codegen


@overload(sincos, inline="always")
def _sincos_overload(x):
    if isinstance(x, (types.Float, types.Integer)):

        def impl(x):
            return _sincos(float(x))

        return impl
    return None


__all__ = ["sincos"]
