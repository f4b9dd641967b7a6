"""Zero-cost array views for the compiled kernels: ``vec`` and ``mat``.

Inside a numba kernel, a slice (``a[3:6]``) or a reshape makes a new array that holds a
reference to its parent: numba counts it with an atomic increment and decrement (~20 ns
the pair here), and its length is a run-time value, so loops over it are not unrolled.
In the filter and the control step these views were most of the time. ``vec`` and
``mat`` build the view directly, with the shape given by the caller (a literal, so the
compiler sees it), sharing the parent's memory: with the kernels compiled without
numba's reference counting (``_nrt=False``) they cost nothing at run time.

The caller guarantees the bounds (the kernels' layouts are fixed and checked once per
call); the parent must be a C-contiguous 1-D array and outlive the view.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba.core import cgutils, config, types
from numba.core.errors import TypingError
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

__all__ = ["vec", "mat", "stack"]


def _check(a: Any) -> None:
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
        raise TypingError(f"vec/mat need a C-contiguous 1-D array, got {a}")


def _view(context: Any, builder: Any, arrty: Any, retty: Any, arr: Any, off: Any,
          shape: list[Any], strides: list[Any]) -> Any:  # fmt: skip
    ary = make_array(arrty)(context, builder, arr)
    out = make_array(retty)(context, builder)
    isz = context.get_abi_sizeof(context.get_data_type(arrty.dtype))
    itemsize = context.get_constant(types.intp, isz)
    populate_array(
        out,
        data=cgutils.gep_inbounds(builder, ary.data, off),
        shape=cgutils.pack_array(builder, shape),
        strides=cgutils.pack_array(builder, [builder.mul(s, itemsize) for s in strides]),
        itemsize=itemsize,
        meminfo=ary.meminfo,
        parent=ary.parent,
    )
    return impl_ret_borrowed(context, builder, retty, out._getvalue())


@intrinsic
def vec(typingctx: Any, a: Any, o: Any, n: Any) -> Any:
    """``a[o : o + n]`` (1-D, C-contiguous) without a bounds check or a reference count."""
    _check(a)
    ret = types.Array(a.dtype, 1, "C", readonly=not a.mutable)
    sig = ret(a, o, n)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        o_, n_ = (context.cast(builder, v, t, types.intp)
                  for v, t in zip(args[1:], sig.args[1:], strict=True))  # fmt: skip
        one = context.get_constant(types.intp, 1)
        return _view(context, builder, sig.args[0], sig.return_type, args[0], o_, [n_], [one])

    return sig, codegen


@intrinsic
def mat(typingctx: Any, a: Any, o: Any, r: Any, c: Any, ld: Any) -> Any:
    """The ``(r, c)`` matrix whose row ``i`` is ``a[o + i * ld : o + i * ld + c]``.

    ``ld = c`` views a row-major block; ``ld > c`` a sub-block of a larger row-major matrix
    (e.g. the lower-right 3x3 of a 6x6: ``mat(a, o + 21, 3, 3, 6)``).
    """
    _check(a)
    ret = types.Array(a.dtype, 2, "A", readonly=not a.mutable)
    sig = ret(a, o, r, c, ld)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        o_, r_, c_, ld_ = (context.cast(builder, v, t, types.intp)
                           for v, t in zip(args[1:], sig.args[1:], strict=True))  # fmt: skip
        one = context.get_constant(types.intp, 1)
        return _view(context, builder, sig.args[0], sig.return_type, args[0], o_,
                     [r_, c_], [ld_, one])  # fmt: skip

    return sig, codegen


@intrinsic
def stack(typingctx: Any, n: Any) -> Any:
    """A float64 scratch array of the literal length ``n`` on the calling kernel's stack
    (uninitialised; valid until that kernel returns): per-thread scratch that allocates
    nothing and stays in L1, for kernels compiled with ``_nrt=False``."""
    if not isinstance(n, types.IntegerLiteral):
        raise TypingError(f"stack(n) needs a literal int length, got {n}")
    ret = types.Array(types.float64, 1, "C")
    sig = ret(n)
    size = int(n.literal_value)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        dty = context.get_data_type(types.float64)
        ptr = cgutils.alloca_once(builder, dty, size=context.get_constant(types.intp, size))
        out = make_array(sig.return_type)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(dty))
        populate_array(
            out,
            data=ptr,
            shape=cgutils.pack_array(builder, [context.get_constant(types.intp, size)]),
            strides=cgutils.pack_array(builder, [itemsize]),
            itemsize=itemsize,
            meminfo=None,
            parent=None,
        )
        return out._getvalue()

    return sig, codegen


if config.DISABLE_JIT:  # NUMBA_DISABLE_JIT=1 (debugging, coverage): plain numpy views

    def vec(a: np.ndarray, o: int, n: int) -> np.ndarray:  # type: ignore[no-redef]
        """``a[o : o + n]``."""
        return a[o : o + n]

    def mat(a: np.ndarray, o: int, r: int, c: int, ld: int) -> np.ndarray:  # type: ignore[no-redef]
        """The ``(r, c)`` matrix whose row ``i`` is ``a[o + i * ld : o + i * ld + c]``."""
        s = a.strides[0]
        return np.lib.stride_tricks.as_strided(a[o:], shape=(r, c), strides=(ld * s, s))

    def stack(n: int) -> np.ndarray:  # type: ignore[no-redef]
        """A float64 scratch array of length ``n``."""
        return np.empty(n)
