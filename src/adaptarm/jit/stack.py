"""Work arrays in the frame of a compiled function, of shapes fixed when it compiles.

:func:`stack_array` makes an intrinsic that returns a float64 C array whose memory is stack
memory of the compiled function that calls it: no allocation and no reference count, and,
since the compiler can see that nothing else points into it, the entries of a small array
indexed by constants (loops over a fixed number of joints, unrolled) can live in registers.
The compiled loop takes its work vectors from it where the kernel set fixes the model's size
(``SHAPE``). The array is valid only while the calling function runs: it is never returned or
stored.
"""

from __future__ import annotations

import math

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


def stack_array(shape: tuple[int, ...]):
    """An intrinsic ``f()`` (no arguments) giving a float64 C array of ``shape`` (ints, fixed
    now) in the calling compiled function's stack frame; its entries are uninitialised."""
    shape = tuple(int(s) for s in shape)
    if not shape or any(s < 1 for s in shape):
        raise ValueError(f"stack_array: shape must be positive integers, got {shape}")
    size = math.prod(shape)
    arrty = types.Array(types.float64, len(shape), "C")
    strides: list[int] = []
    acc = 8
    for s in reversed(shape):
        strides.insert(0, acc)
        acc *= s

    @intrinsic
    def make(typingctx):
        def codegen(context, builder, sig, args):
            ary = make_array(arrty)(context, builder)
            data = cgutils.alloca_once(builder, context.get_value_type(types.float64), size=size)
            intp = lambda v: context.get_constant(types.intp, v)  # noqa: E731
            populate_array(
                ary,
                data=data,
                shape=[intp(v) for v in shape],
                strides=[intp(v) for v in strides],
                itemsize=intp(8),
                meminfo=None,
            )
            return ary._getvalue()

        return arrty(), codegen

    return make
