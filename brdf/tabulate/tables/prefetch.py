"""A software prefetch for compiled kernels: ``prefetch(a, i, j, k)`` asks the CPU to
bring the cache line holding ``a[i, j, k, 0]`` of a 4-d array towards L1 (LLVM's
``llvm.prefetch``, read, high locality; ``prefetcht0`` on x86). It has no effect on
results and cannot fault; kernels call it for a query some iterations ahead so that the
table's cache misses overlap with the work of the queries in between."""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_I32 = ir.IntType(32)


@intrinsic
def prefetch(typingctx, arr, i, j, k):
    if not (isinstance(arr, types.Array) and arr.ndim == 4):
        return None
    sig = types.void(arr, i, j, k)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        inds = [context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], signature.args[1:])]
        inds.append(context.get_constant(types.intp, 0))
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, inds)
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, _I32, _I32, _I32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        # (address, read = 0, locality = 3: keep in all levels, data cache = 1)
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(_I32, 0), ir.Constant(_I32, 3),
                          ir.Constant(_I32, 1)])
        return context.get_dummy_value()

    return sig, codegen
