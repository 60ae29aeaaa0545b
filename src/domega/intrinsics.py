"""Two LLVM operations Numba has no name for, as compiled intrinsics: the one home of each.

* :func:`prefetch` hints the processor to bring an array element's cache line in ahead of use
  (``llvm.prefetch``: no load, no fault, no value), used where a kernel knows its next random
  access early: the cut's next likely node (CONV-CUT) and MIS's next alias draw (CONV-MIS).
* :func:`float_bits` reads a float64's bits as an int64 in a register: for a float >= 0 they grow
  with it, so ``float_bits(k) >> CLASS_SHIFT`` is a priority class (:data:`CLASS_SHIFT`), the rule of
  the cut's queue (CONV-CUT) and of the bake's bucket queue (:mod:`domega.engine.heap`).

Neither changes any value a kernel computes.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

#: a float64 >= 0's priority class is its bits shifted right by this: the exponent and the top two
#: mantissa bits, four classes per octave, monotone in the value, each spanning a factor of at most 5/4
CLASS_SHIFT = 50


@intrinsic
def float_bits(typingctx, x):
    """The bits of a float64 as an int64 (a register move: no store and reload through memory)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(x), codegen


def _prefetch_name() -> str:
    """The intrinsic's name as this LLVM mangles its pointer argument: ``p0`` (opaque pointers,
    LLVM >= 17) or ``p0i8`` (typed i8*, older LLVMs that numba >= 0.59 may bring)."""
    from llvmlite import binding

    return "llvm.prefetch.p0" if binding.llvm_version_info[0] >= 17 else "llvm.prefetch.p0i8"


@intrinsic
def prefetch(typingctx, arr, i, j):
    """Ask the processor to fetch the cache line of ``arr[i, j]`` (``arr[i]`` for 1-D, j unused) into
    every cache level: the hint ``llvm.prefetch`` (read, high locality), no load, no fault, no result;
    an index out of range is harmless (a prefetch never faults)."""
    if not (isinstance(arr, types.Array) and arr.ndim in (1, 2) and isinstance(i, types.Integer)
            and isinstance(j, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        inds = [context.cast(builder, args[1], signature.args[1], types.intp)]
        if aryty.ndim == 2:
            inds.append(context.cast(builder, args[2], signature.args[2], types.intp))
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, inds)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            _prefetch_name())
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.none(arr, i, j), codegen
