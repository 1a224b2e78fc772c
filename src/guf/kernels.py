"""numba's options for guf's compiled kernels: the functions called at every plant step that allocate nothing.

numba counts references to every array a compiled function is handed, an atomic increment on entry and a
decrement on exit per array and call, unless its pruning pass proves them redundant, which it rarely does in a
function with branches and calls (a NamedTuple of parameters counts each of its arrays). In the plant's step
that was a third of the time: ~80 counts per derivative call. A kernel is compiled without numba's runtime
(``_nrt=False``, an option numba uses in its own code, e.g. ``numba.cpython.unicode``, but does not document),
so nothing is counted; it may not allocate (numba refuses to compile one that does) and works in arrays its
caller made. Every kernel and every function it calls carries the option itself: a callee inherits a caller's
option only when it is compiled for that caller, and one compiled first for a Python call (or loaded from
numba's cache) would be shared with its reference counts. The arithmetic is the same either way.
"""

from numba.core import cgutils, types
from numba.extending import intrinsic

#: the options: ``@njit(**KERNEL)``
KERNEL = {"cache": True, "_nrt": False}



def _stack_buffer(dtype):
    """An intrinsic ``f(N)``: a pointer to N (a compile-time constant) values of dtype on the calling kernel's
    stack frame (an alloca in its entry block)."""

    @intrinsic
    def buffer(typingctx, n):
        if not isinstance(n, types.IntegerLiteral):
            return None
        size = n.literal_value

        def codegen(context, builder, signature, args):
            return cgutils.alloca_once(builder, context.get_value_type(dtype), size=size)

        return types.CPointer(dtype)(n), codegen

    return buffer


#: ``b = stack_f64(N)``: a kernel's scratch space of N float64 (N a constant: a module global) on its stack frame,
#: read and written as ``b[i]`` (a kernel cannot allocate an array, and numba's ``carray`` view of a pointer
#: needs its runtime too); ``stack_i64`` the same of int64
stack_f64 = _stack_buffer(types.float64)
stack_i64 = _stack_buffer(types.int64)
